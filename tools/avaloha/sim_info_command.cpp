// `avaloha sim` and `avaloha sim info`: what a task's scene holds (no rendering, starts fast).
#include <iostream>

#include "common.hpp"
#include "sim/task.hpp"
#include "sim/world.hpp"

namespace avaloha::cli {
namespace {

using json = nlohmann::json;

int run_info(const std::string& task, bool two_arm, bool as_json) {
  sim::WorldOptions wo;
  wo.av_arm = !two_arm;
  sim::World w(task, wo);
  const auto& t = w.task();
  json j = {{"task", std::string(t.name)},
            {"description", std::string(t.description)},
            {"episode_length", t.episode_length},
            {"control_period_s", w.control_period()},
            {"max_stage", t.max_stage},
            {"joints", w.joint_count()},
            {"cameras", w.camera_names()},
            {"nq", w.model()->nq},
            {"nv", w.model()->nv},
            {"ngeom", w.model()->ngeom}};
  json stages = json::array();
  for (const auto s : t.stage_names)
    stages.push_back(std::string(s));
  j["stages"] = stages;
  if (as_json) {
    print_json(j);
  } else {
    std::cout << t.name << ": " << t.description << "\n  " << t.episode_length << " steps of "
              << w.control_period() << " s, stages:";
    for (std::size_t i = 0; i < t.stage_names.size(); ++i)
      std::cout << " " << i + 1 << "=" << t.stage_names[i];
    std::cout << "\n  " << w.joint_count() << " joints, cameras:";
    for (const auto& c : w.camera_names())
      std::cout << " " << c;
    std::cout << "\n";
  }
  return 0;
}

}  // namespace

CLI::App* register_sim(CLI::App& app) {
  auto* simc = app.add_subcommand("sim", "the MuJoCo simulation: render cameras, describe tasks");
  simc->require_subcommand(1);
  std::vector<std::string> names;
  for (const auto& t : sim::all_tasks())
    names.emplace_back(t.name);
  auto* info = simc->add_subcommand("info", "describe a task scene");
  auto task = std::make_shared<std::string>("peg_insertion");
  auto two = std::make_shared<bool>(false);
  auto js = std::make_shared<bool>(false);
  info->add_option("--task", *task, "task")->check(CLI::IsMember(names));
  info->add_flag("--two-arm", *two, "the 2-arm scene");
  info->add_flag("--json", *js, "JSON output");
  info->callback([=] {
    try {
      throw CLI::RuntimeError(run_info(*task, *two, *js));
    } catch (const sim::SimError& e) {
      std::cerr << "avaloha sim info: " << e.what() << "\n";
      throw CLI::RuntimeError(2);
    }
  });
  return simc;
}

}  // namespace avaloha::cli
