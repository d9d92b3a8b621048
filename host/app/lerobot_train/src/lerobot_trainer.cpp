// lerobot-train on our episodes (lerobot_trainer.hpp). The flags are LeRobot's TrainPipelineConfig
// and ACTConfig field names (../shared/docs/act_lerobot_facts.md, section 1, and
// lerobot_dataset_facts.md, section 8); the sizes come from our presets, so `--preset compact`
// trains the same architecture with either trainer.
#include "app/lerobot_trainer.hpp"

#include <fcntl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "app/config_error.hpp"
#include "app/find_program.hpp"
#include "app/folder_lock.hpp"
#include "app/lerobot_dataset.hpp"
#include "app/lerobot_export.hpp"
#include "host/act/policy.hpp"

namespace avaloha::app {

namespace fs = std::filesystem;
using json = nlohmann::json;

namespace {

std::string number(double v) {
  std::ostringstream s;
  s.precision(10);
  s << v;
  return s.str();
}

bool is_lerobot(const std::string& dir) {
  return fs::exists(fs::path(dir) / "meta" / "info.json");
}

}  // namespace

json LeRobotTrainPlan::to_json() const {
  return {{"dataset_root", dataset_root},
          {"export_needed", export_needed},
          {"resuming", resuming},
          {"argv", argv}};
}

LeRobotTrainPlan plan_lerobot_train(const LeRobotTrainRequest& q) {
  if (q.preset != "lerobot" && q.preset != "compact")
    throw ConfigError("--preset " + q.preset +
                      " is avaloha's own (a narrower ResNet-18 LeRobot cannot build): with "
                      "--trainer lerobot use compact or lerobot");
  std::vector<std::string> cameras;
  try {
    cameras = act::cameras_of_configuration(q.configuration);
  } catch (const std::invalid_argument& e) {
    throw ConfigError(std::string("--cameras: ") + e.what());
  }
  int height = 0, width = 0;
  if (std::sscanf(q.image.c_str(), "%dx%d", &height, &width) != 2 || height < 32 || width < 32)
    throw ConfigError("--image must be HxW, at least 32x32");
  if (q.dataset.empty() || !fs::is_directory(q.dataset))
    throw ConfigError("--dataset " + q.dataset + ": not a folder of episodes or a LeRobot dataset");
  if (q.steps < 1 || q.batch < 1 || q.chunk < 1 || q.checkpoint_every < 1)
    throw ConfigError("--steps, --batch, --chunk and --checkpoint-every must be >= 1");
  if (q.command.empty() || q.command[0].empty())
    throw ConfigError("--lerobot-train: name the lerobot-train command");

  LeRobotTrainPlan p;
  const fs::path out = fs::absolute(q.out).lexically_normal();
  if (is_lerobot(q.dataset)) {
    // Used as it is: it must hold exactly the configuration's cameras at the model's size.
    const LeRobotDataset d = read_lerobot_dataset(q.dataset);
    std::vector<std::string> want;
    for (const auto& c : cameras)
      want.push_back("observation.images." + c);
    auto have = d.cameras;
    std::sort(have.begin(), have.end());
    std::sort(want.begin(), want.end());
    if (have != want)
      throw ConfigError("--dataset " + q.dataset + " has other cameras than " + q.configuration +
                        " (lerobot-train trains on every camera a dataset has): export the "
                        "episodes with --cameras, or give the HDF5 folder and it is done here");
    for (const auto& f : d.features)
      if (f.dtype == "video" && f.shape.size() == 3 &&
          (f.shape[0] != height || f.shape[1] != width))
        throw ConfigError("--dataset " + q.dataset + ": " + f.name + " is " +
                          std::to_string(f.shape[1]) + "x" + std::to_string(f.shape[0]) +
                          " but --image is " + q.image + " (LeRobot trains at the dataset's size)");
    p.dataset_root = fs::absolute(q.dataset).lexically_normal().string();
  } else {
    p.dataset_root = (out / "lerobot_dataset").string();
    p.export_needed = !is_lerobot(p.dataset_root);
  }

  act::ActConfig c = act::preset(q.preset);
  if (q.dropout >= 0) c.dropout = q.dropout;
  const fs::path lerobot_out = out / "lerobot";
  const fs::path last_config =
      lerobot_out / "checkpoints" / "last" / "pretrained_model" / "train_config.json";
  p.argv = q.command;
  if (fs::exists(last_config)) {
    // LeRobot resumes from the config it saved with the checkpoint.
    p.resuming = true;
    p.argv.insert(p.argv.end(), {"--config_path=" + last_config.string(), "--resume=true"});
    return p;
  }
  const std::string name = "avaloha_" + out.filename().string();
  const std::vector<std::string> args = {
      "--dataset.repo_id=local/" + name,
      "--dataset.root=" + p.dataset_root,
      "--policy.type=act",
      "--policy.push_to_hub=false",
      "--policy.device=" + q.device,
      "--policy.chunk_size=" + std::to_string(q.chunk),
      "--policy.n_action_steps=" + std::to_string(q.chunk),
      "--policy.dim_model=" + std::to_string(c.dim_model),
      "--policy.n_heads=" + std::to_string(c.n_heads),
      "--policy.dim_feedforward=" + std::to_string(c.dim_feedforward),
      "--policy.n_encoder_layers=" + std::to_string(c.n_encoder_layers),
      "--policy.n_decoder_layers=" + std::to_string(c.n_decoder_layers),
      "--policy.n_vae_encoder_layers=" + std::to_string(c.n_vae_encoder_layers),
      "--policy.latent_dim=" + std::to_string(c.latent_dim),
      "--policy.dropout=" + number(c.dropout),
      "--policy.kl_weight=" + number(c.kl_weight),
      "--policy.optimizer_lr=" + number(q.lr),
      "--policy.optimizer_lr_backbone=" + number(q.lr_backbone),
      "--policy.optimizer_weight_decay=" + number(c.weight_decay),
      "--output_dir=" + lerobot_out.string(),
      "--job_name=" + name,
      "--steps=" + std::to_string(q.steps),
      "--batch_size=" + std::to_string(q.batch),
      "--save_freq=" + std::to_string(q.checkpoint_every),
      "--log_freq=" + std::to_string(q.log_every),
      "--seed=" + std::to_string(q.seed % 2147483647ULL),
      "--wandb.enable=false"};
  p.argv.insert(p.argv.end(), args.begin(), args.end());
  p.argv.insert(p.argv.end(), q.extra.begin(), q.extra.end());
  return p;
}

std::vector<std::string> command_words(const std::string& text) {
  std::vector<std::string> words;
  std::istringstream in(text);
  for (std::string w; in >> w;)
    words.push_back(w);
  return words;
}

LeRobotTrainResult run_lerobot_train(const LeRobotTrainRequest& q, const LeRobotTrainPlan& p) {
  const std::string program = find_program(p.argv[0]);
  if (program.empty())
    throw ConfigError(p.argv[0] +
                      " is not installed here (pip install lerobot in the Python that trains, "
                      "or name its lerobot-train with --lerobot-train)");
  const fs::path out = fs::absolute(q.out).lexically_normal();
  fs::create_directories(out);
  const FolderLock lock(out, ".train.lock", "trained by another avaloha train");
  if (p.export_needed) {
    LeRobotExportRequest rq;
    rq.from = q.dataset;
    rq.out = p.dataset_root;
    rq.cameras = act::cameras_of_configuration(q.configuration);
    rq.video.codec = q.codec;
    (void)export_lerobot(rq);
  }
  std::vector<char*> argv;
  for (const auto& a : p.argv)
    argv.push_back(const_cast<char*>(a.c_str()));
  argv.push_back(nullptr);
  const pid_t pid = ::fork();
  if (pid < 0)
    throw ConfigError(std::string("cannot start lerobot-train: ") + std::strerror(errno));
  if (pid == 0) {
    ::execv(program.c_str(), argv.data());
    std::_Exit(127);
  }
  int status = 0;
  while (::waitpid(pid, &status, 0) < 0 && errno == EINTR) {
  }
  const int code = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
  // Where eval and the sweep look: OUT/checkpoints/last/pretrained_model, as our trainer writes.
  const fs::path link = out / "checkpoints";
  std::error_code ec;
  if (fs::exists(out / "lerobot" / "checkpoints") && !fs::exists(link, ec))
    fs::create_directory_symlink("lerobot/checkpoints", link, ec);
  LeRobotTrainResult r;
  r.exit_code = code;
  r.checkpoint = (out / "checkpoints" / "last").string();
  r.log = {{"trainer", "lerobot"}, {"dataset", q.dataset}, {"cameras", q.configuration},
           {"preset", q.preset},   {"plan", p.to_json()},  {"checkpoint", r.checkpoint},
           {"exit_code", code}};
  if (code == 0) {
    std::ofstream log(out / "train_log.json");
    log << r.log.dump(2) << "\n";
    log.close();
    if (!log) throw ConfigError((out / "train_log.json").string() + ": could not be written");
  }
  return r;
}

}  // namespace avaloha::app
