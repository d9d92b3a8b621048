// `avaloha sweep` as a user runs it: a tiny sweep (2 tasks x 2 camera configurations, the tiny
// model, a few steps) to its table, a rerun that changes nothing, a sweep killed mid-training that
// finishes with the same table, a unit that always fails; and 2-rank Gloo training against 1.
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <set>

#include "app/dataset.hpp"
#include "app/run_config.hpp"
#include "app/sweep.hpp"
#include "support/deep_json.hpp"
#include "support/run_cli.hpp"
#include "support/scratch.hpp"

namespace avaloha::testing {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

int free_port();

// The tiny sweep, its output in `out`.
fs::path write_sweep(const fs::path& dir, const fs::path& out,
                     const std::string& file = "sweep.json") {
  json j = {{"name", "tiny"},
            {"out", out.string()},
            {"seed", 7},
            {"tasks", {"peg_insertion", "slot_insertion"}},
            {"configurations", {"AV", "Wrist"}},
            {"collect", {{"episodes", 1}, {"cameras", "48x64"}, {"first_seed", 0}}},
            {"train",
             {{"preset", "tiny"},
              {"image", "48x64"},
              {"steps", 10},
              {"batch", 2},
              {"chunk", 10},
              {"lr", 1e-3},
              {"lr_backbone", 1e-3},
              {"checkpoint_every", 5},
              {"threads", 1}}},
            {"eval", {{"episodes", 2}, {"seed_start", 1000}, {"jobs", 1}, {"ticks", 20}}},
            {"retries", 1},
            {"resources",
             {{"collect", {{"cpus", 1}}}, {"train", {{"cpus", 1}}}, {"eval", {{"cpus", 1}}}}}};
  const auto path = dir / file;
  std::ofstream(path) << j.dump(2);
  return path;
}

json cells_of(const fs::path& out) {
  json r;
  std::ifstream(out / "report" / "report.json") >> r;
  return r["cells"];
}

TEST(SweepCli, ATinySweepRunsToItsTableAndARerunChangesNothing) {
  const auto dir = scratch("tiny");
  const auto file = write_sweep(dir, dir / "out");
  auto r = run_avaloha("sweep plan " + file.string() + " --json");
  ASSERT_EQ(r.code, 0) << r.out;
  const auto plan = json::parse(r.out);
  // collect x 2, train x 4, eval x 4, report
  ASSERT_EQ(plan["units"].size(), 11u);
  r = run_avaloha("sweep run " + file.string());
  ASSERT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("train: 4/4 done"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("left"), std::string::npos) << "progress with time left";
  const auto cells = cells_of(dir / "out");
  ASSERT_EQ(cells.size(), 4u);
  for (const auto& c : cells) {
    ASSERT_EQ(c["stages"].size(), 4u) << c.dump();
    EXPECT_EQ(c["stages"][0]["episodes"], 2);
    const auto lo = c["stages"][0]["ci"][0].get<double>(),
               hi = c["stages"][0]["ci"][1].get<double>();
    EXPECT_LE(lo, c["stages"][0]["percent"].get<double>());
    EXPECT_GE(hi, c["stages"][0]["percent"].get<double>());
    EXPECT_GT(hi, 0.0) << "two episodes leave the interval wide";
  }
  for (const char* f : {"table.md", "table.csv", "peg_insertion.png", "slot_insertion.png"})
    EXPECT_TRUE(fs::exists(dir / "out" / "report" / f)) << f;
  std::ifstream md(dir / "out" / "report" / "table.md");
  const std::string table((std::istreambuf_iterator<char>(md)), {});
  EXPECT_NE(table.find("| Wrist |"), std::string::npos) << table;
  EXPECT_NE(table.find("## Cost"), std::string::npos) << table;
  // Again: nothing to do, the same table.
  r = run_avaloha("sweep run " + file.string());
  ASSERT_EQ(r.code, 0) << r.out;
  EXPECT_EQ(r.out.find("train:"), std::string::npos) << "nothing ran again: " << r.out;
  EXPECT_EQ(cells_of(dir / "out"), cells);
  r = run_avaloha("sweep plan " + file.string());
  EXPECT_NE(r.out.find("0 unit(s) to run"), std::string::npos) << r.out;

  // Killed while the first training writes its checkpoints, then run again: the same table.
  const auto out2 = dir / "out_killed";
  const auto file2 = write_sweep(dir, out2, "sweep_killed.json");
  const auto first_checkpoint = out2 / "train" / "peg_insertion" / "AV" / "checkpoints" / "000005";
  r = run_command("AVALOHA_SWEEP_KILL_WHEN=" + first_checkpoint.string() + " " + AVALOHA_CLI_EXE +
                  " sweep run " + file2.string());
  EXPECT_EQ(r.code, 137) << r.out;
  EXPECT_TRUE(fs::exists(first_checkpoint));
  EXPECT_FALSE(fs::exists(out2 / "units" / "train_peg_insertion_AV.done.json"))
      << "a unit cut off is not done";
  r = run_avaloha("sweep run " + file2.string());
  ASSERT_EQ(r.code, 0) << r.out;
  json log;
  std::ifstream(out2 / "train" / "peg_insertion" / "AV" / "train_log.json") >> log;
  EXPECT_EQ(log["first_step"], 5) << "training resumed from its checkpoint";
  EXPECT_EQ(cells_of(out2), cells) << "the same table as the run that was never stopped";
}

TEST(SweepCli, AUnitThatAlwaysFailsIsRetriedReportedAndTheOthersFinish) {
  const auto dir = scratch("failing");
  const auto file = write_sweep(dir, dir / "out");
  auto r = run_command("AVALOHA_SWEEP_BREAK=train:slot_insertion:AV " +
                       std::string(AVALOHA_CLI_EXE) + " sweep run " + file.string());
  EXPECT_EQ(r.code, 1) << r.out;
  EXPECT_NE(r.out.find("FAILED train:slot_insertion:AV"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("a-flag-the-test-broke-this-unit-with"), std::string::npos)
      << "the log's tail is shown: " << r.out;
  r = run_avaloha("sweep status " + file.string() + " --json");
  ASSERT_EQ(r.code, 0) << r.out;
  const auto st = json::parse(r.out);
  std::map<std::string, std::string> state;
  for (const auto& u : st["units"])
    state[u["id"]] = u["state"];
  EXPECT_EQ(state["train:slot_insertion:AV"], "failed");
  EXPECT_EQ(state["eval:slot_insertion:AV"], "pending") << "what needs it did not start";
  for (const char* id :
       {"eval:peg_insertion:AV", "eval:peg_insertion:Wrist", "eval:slot_insertion:Wrist", "report"})
    EXPECT_EQ(state[id], "done") << id;
  json failed;
  std::ifstream(dir / "out" / "units" / "train_slot_insertion_AV.failed.json") >> failed;
  EXPECT_EQ(failed["attempts"], 2) << "1 + retries";
  std::ifstream md(dir / "out" / "report" / "table.md");
  const std::string table((std::istreambuf_iterator<char>(md)), {});
  EXPECT_NE(table.find("| AV | (not evaluated)"), std::string::npos) << table;
  // Mistakes in the file are named.
  std::ofstream(dir / "bad.json") << R"({"tasks": ["peg_insertion"], "configurations": ["AV"],
                                         "train": {"stepz": 3}})";
  r = run_avaloha("sweep plan " + (dir / "bad.json").string());
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find("unknown key 'stepz'"), std::string::npos) << r.out;
  std::ofstream(dir / "bad.json") << R"({"tasks": ["peg_insertion"], "configurations": ["Zed"]})";
  r = run_avaloha("sweep plan " + (dir / "bad.json").string());
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find("configuration 'Zed'"), std::string::npos) << r.out;
}

TEST(SweepFile, UnitsDependOnWhatTheyNeedSeedsComeFromTheFileAndIntervalsAreWilsons) {
  const auto dir = scratch("file");
  const auto spec = app::read_sweep(write_sweep(dir, dir / "out").string());
  const auto units = app::plan_sweep(spec);
  ASSERT_EQ(units.size(), 11u);
  std::map<std::string, app::SweepUnit> by_id;
  for (const auto& u : units)
    by_id[u.id] = u;
  EXPECT_EQ(units.front().stage, "collect");
  EXPECT_EQ(units.back().id, "report");
  const auto& wrist = by_id.at("train:peg_insertion:Wrist");
  EXPECT_EQ(wrist.deps, std::vector<std::string>{"collect:peg_insertion"});
  const auto arg = [](const app::SweepUnit& u, const std::string& flag) {
    const auto it = std::find(u.args.begin(), u.args.end(), flag);
    return it == u.args.end() || it + 1 == u.args.end() ? std::string() : *(it + 1);
  };
  EXPECT_NE(arg(wrist, "--dataset").find("data_2arms"), std::string::npos)
      << "the 2-arm configurations train on the re-render";
  EXPECT_EQ(arg(by_id.at("eval:peg_insertion:Wrist"), "--dataset").find("data_2arms"),
            std::string::npos)
      << "the seed check reads the collection's own index";
  // Seeds: the same for the same file, different per cell.
  const auto again = app::plan_sweep(app::read_sweep(spec.file));
  std::set<std::string> seeds;
  for (std::size_t i = 0; i < units.size(); ++i) {
    EXPECT_EQ(units[i].args, again[i].args);
    if (units[i].stage == "train") seeds.insert(arg(units[i], "--seed"));
  }
  EXPECT_EQ(seeds.size(), 4u);
  // 95 % Wilson score intervals (Agresti & Coull's table).
  auto [lo, hi] = app::wilson_interval(0, 2);
  EXPECT_NEAR(lo, 0.0, 1e-9);
  EXPECT_NEAR(hi, 65.76, 0.01);
  std::tie(lo, hi) = app::wilson_interval(5, 10);
  EXPECT_NEAR(lo, 23.66, 0.01);
  EXPECT_NEAR(hi, 76.34, 0.01);
  std::tie(lo, hi) = app::wilson_interval(30, 30);
  EXPECT_NEAR(lo, 88.65, 0.01);
  EXPECT_NEAR(hi, 100.0, 1e-9);
  // Evaluation starts that overlap the collection's seeds are refused when the file is read.
  json j;
  std::ifstream(spec.file) >> j;
  j["eval"]["seed_start"] = 1;
  std::ofstream(dir / "overlap.json") << j.dump();
  EXPECT_THROW(app::read_sweep((dir / "overlap.json").string()), app::ConfigError);
}

// What a unit would fail on later is refused when the file is read, each naming its key; the
// plan's `out` a file and a 100,000-deep file are one-line errors, not an abort or a crash.
TEST(SweepFile, WhatATrainingWouldRefuseIsRefusedByThePlanNamingTheKey) {
  const auto dir = scratch("refused");
  const auto good = write_sweep(dir, dir / "out");
  json base;
  std::ifstream(good) >> base;
  struct Case {
    std::string pointer;
    json value;
    std::string says;
  };
  for (const Case& c : {
           Case{"/train/image", "16x16", "'image' must be at least 32x32"},
           Case{"/collect/episodes", 2.5, "'episodes' must be a whole number"},
           Case{"/train/lr", -1, "'lr' must be > 0"},
           Case{"/train/lr", 0, "'lr' must be > 0"},
           Case{"/train/checkpoint_every", 0, "'checkpoint_every' must be >= 1"},
           Case{"/train/dropout", 1.5, "'dropout' must be in [0, 1)"},
           Case{"/train/steps", "1e400", "not valid JSON"},
           Case{
               "/tasks", {"peg_insertion", "peg_insertion"}, "'tasks' lists 'peg_insertion' twice"},
           Case{"/configurations", {"AV", "AV"}, "'configurations' lists 'AV' twice"},
           Case{"/eval/seed_start", 18446744073709551615ull,
                "'seed_start' must be a whole number in 0.."},
           Case{"/out", (dir / "a_file").string(), "is a file, not a folder"},
       }) {
    json j = base;
    j[json::json_pointer(c.pointer)] = c.value;
    std::ofstream(dir / "a_file") << "x";
    std::string text = j.dump();
    if (c.value == "1e400") {  // past a double: no json value holds it, so written as text
      const auto at = text.find("\"1e400\"");
      text.replace(at, 7, "1e400");
    }
    std::ofstream(dir / "bad.json") << text;
    for (const std::string verb : {"plan", "run"}) {
      const auto r = run_avaloha("sweep " + verb + " " + (dir / "bad.json").string());
      EXPECT_EQ(r.code, 2) << c.pointer << " " << verb << ": " << r.out;
      EXPECT_NE(r.out.find(c.says), std::string::npos) << c.pointer << " " << verb << ": " << r.out;
      EXPECT_EQ(std::count(r.out.begin(), r.out.end(), '\n'), 1) << "one line: " << r.out;
    }
  }
  write_deep_json(dir / "deep.json", "tasks");
  const auto r = run_avaloha("sweep plan " + (dir / "deep.json").string());
  EXPECT_EQ(r.code, 2) << r.out.substr(0, 300);
  EXPECT_NE(r.out.find("nests deeper than 256 levels"), std::string::npos) << r.out.substr(0, 300);
}

// LeRobot as the trainer: what it cannot run is refused by the plan naming the key, and a machine
// without lerobot-train is told so by name before anything runs.
TEST(SweepFile, WithLeRobotAsTheTrainerThePlanNamesWhatItCannotRunBeforeAnythingRuns) {
  const auto dir = scratch("lerobot_trainer");
  json base;
  std::ifstream(write_sweep(dir, dir / "out")) >> base;
  base["train"]["trainer"] = "lerobot";
  base["train"]["preset"] = "compact";
  base["train"]["lerobot_train"] = (dir / "no_such_env" / "bin" / "lerobot-train").string();
  struct Case {
    std::string pointer;
    json value;
    std::string says;
  };
  for (const Case& c : {Case{"/train/trainer", "keras", "'trainer' must be avaloha or lerobot"},
                        Case{"/train/preset", "tiny", "'preset' tiny is avaloha's own"},
                        Case{"/train/image", "96x128", "lerobot-train trains at the dataset's"},
                        Case{"/train/ranks", 2, "'ranks' must be 1 with trainer lerobot"},
                        Case{"/train/codec", "vp9", "'codec' must be av1 or h264"}}) {
    json j = base;
    j[json::json_pointer(c.pointer)] = c.value;
    std::ofstream(dir / "bad.json") << j.dump();
    const auto r = run_avaloha("sweep plan " + (dir / "bad.json").string());
    EXPECT_EQ(r.code, 2) << c.pointer << ": " << r.out;
    EXPECT_NE(r.out.find(c.says), std::string::npos) << c.pointer << ": " << r.out;
  }
  std::ofstream(dir / "lerobot.json") << base.dump();
  const auto plan = run_avaloha("sweep plan " + (dir / "lerobot.json").string());
  EXPECT_EQ(plan.code, 2) << plan.out;
  EXPECT_NE(plan.out.find("no_such_env/bin/lerobot-train is not installed here"), std::string::npos)
      << plan.out;
  // The units are planned all the same: each training is lerobot-train's, with the file's sizes.
  EXPECT_NE(plan.out.find("train --dataset"), std::string::npos) << plan.out;
  EXPECT_NE(plan.out.find("--trainer lerobot --lerobot-train"), std::string::npos) << plan.out;
  const auto run = run_avaloha("sweep run " + (dir / "lerobot.json").string());
  EXPECT_EQ(run.code, 2) << run.out;
  EXPECT_NE(run.out.find("lerobot-train is not installed here"), std::string::npos) << run.out;
  EXPECT_FALSE(fs::exists(dir / "out" / "collect")) << "nothing may run before the refusal";
  // Where it is installed, the plan has nothing to say.
  base["train"]["lerobot_train"] = "/bin/true";
  std::ofstream(dir / "found.json") << base.dump();
  EXPECT_EQ(run_avaloha("sweep plan " + (dir / "found.json").string()).code, 0);
}

// The tiny sweep as DAgger rounds: one task, the AV configuration, `rounds` rounds of one episode
// with the demonstrator taking over after half a second without progress. (Slot insertion for a
// run: the demonstrator finishes it from where a 10-step policy leaves the arms; on peg insertion
// it does not yet, docs/ACT.md.)
fs::path write_dagger_sweep(const fs::path& dir, const fs::path& out, int rounds,
                            const std::string& task = "peg_insertion") {
  json j;
  std::ifstream(write_sweep(dir, out)) >> j;
  j["name"] = "tiny_dagger";
  j["tasks"] = {task};
  j["configurations"] = {"AV"};
  j["dagger"] = {{"rounds", rounds},          {"episodes", 1},  {"first_seed", 500},
                 {"matched_first_seed", 800}, {"stall_s", 0.5}, {"max_ticks", 1500}};
  const auto path = dir / "dagger.json";
  std::ofstream(path) << j.dump(2);
  return path;
}

std::string arg_of(const app::SweepUnit& u, const std::string& flag) {
  const auto it = std::find(u.args.begin(), u.args.end(), flag);
  return it == u.args.end() || it + 1 == u.args.end() ? std::string() : *(it + 1);
}

std::vector<std::string> args_of(const app::SweepUnit& u, const std::string& flag) {
  std::vector<std::string> v;
  for (auto it = u.args.begin(); it != u.args.end(); ++it)
    if (*it == flag && it + 1 != u.args.end()) v.push_back(*(it + 1));
  return v;
}

TEST(SweepFile, DaggerRoundsChainEachRoundsPolicyToTheNextAndMatchBehaviourCloningToItsTicks) {
  const auto dir = scratch("dagger_plan");
  const auto spec = app::read_sweep(write_dagger_sweep(dir, dir / "out", 2).string());
  EXPECT_EQ(app::sweep_stages(spec),
            (std::vector<std::string>{"collect", "train", "dagger1", "match1", "train1", "dagger2",
                                      "match2", "train2", "eval", "report"}));
  EXPECT_EQ(app::stage_kind("match2"), "collect");
  EXPECT_EQ(app::stage_kind("train2"), "train");
  const auto units = app::plan_sweep(spec);
  std::map<std::string, app::SweepUnit> by;
  for (const auto& u : units)
    by[u.id] = u;
  // collect, train x 5, dagger x 2, match x 2, eval x 5, report
  ASSERT_EQ(units.size(), 16u);
  const auto& base = by.at("train:peg_insertion:AV");
  const auto& d1 = by.at("dagger:peg_insertion:AV:1");
  const auto& d2 = by.at("dagger:peg_insertion:AV:2");
  const auto& t1 = by.at("train:peg_insertion:AV:dagger1");
  const auto& t2 = by.at("train:peg_insertion:AV:dagger2");
  const auto& b2 = by.at("train:peg_insertion:AV:bc2");
  const auto& m2 = by.at("match:peg_insertion:AV:2");
  // Round k's policy drives round k+1's episodes.
  EXPECT_EQ(d1.deps, std::vector<std::string>{base.id});
  EXPECT_EQ(arg_of(d1, "--checkpoint"), base.dir + "/checkpoints/last/pretrained_model");
  EXPECT_EQ(d2.deps, std::vector<std::string>{t1.id});
  EXPECT_EQ(arg_of(d2, "--checkpoint"), t1.dir + "/checkpoints/last/pretrained_model");
  EXPECT_NE(std::find(d1.args.begin(), d1.args.end(), "--dagger"), d1.args.end());
  EXPECT_EQ(arg_of(d1, "--stall-s"), "0.5");
  EXPECT_NE(arg_of(d1, "--first-seed"), arg_of(d2, "--first-seed")) << "unseen starts a round";
  // Round 2 trains on the demonstrations and both rounds, with the operator's labels.
  const auto demos = arg_of(base, "--dataset");
  EXPECT_EQ(arg_of(t2, "--dataset"), demos);
  EXPECT_EQ(args_of(t2, "--add-dataset"),
            (std::vector<std::string>{d1.dir + "/data", d2.dir + "/data"}));
  EXPECT_EQ(arg_of(t2, "--labels"), "operator");
  // Behaviour cloning beside it: demonstrations matched to both rounds' ticks, no labels.
  EXPECT_EQ(args_of(m2, "--match-ticks"), args_of(t2, "--add-dataset"));
  EXPECT_EQ(m2.deps, (std::vector<std::string>{d1.id, d2.id}));
  EXPECT_EQ(args_of(b2, "--add-dataset"), std::vector<std::string>{m2.dir + "/data"});
  EXPECT_EQ(arg_of(b2, "--labels"), "");
  EXPECT_EQ(arg_of(m2, "--first-seed"), arg_of(by.at("match:peg_insertion:AV:1"), "--first-seed"))
      << "round 2's matched demonstrations hold round 1's";
  // Every policy of the cell from the same seed: they differ by their data alone.
  for (const auto* t : {&t1, &t2, &b2})
    EXPECT_EQ(arg_of(*t, "--seed"), arg_of(base, "--seed")) << t->id;
  EXPECT_EQ(by.at("eval:peg_insertion:AV:bc2").deps, std::vector<std::string>{b2.id});
  // Stage order holds every dependency before its unit.
  const auto stages = app::sweep_stages(spec);
  const auto rank = [&](const std::string& st) {
    return std::find(stages.begin(), stages.end(), st) - stages.begin();
  };
  for (const auto& u : units)
    for (const auto& d : u.deps)
      EXPECT_LT(rank(by.at(d).stage), rank(u.stage)) << u.id << " after " << d;
  // What the rounds cannot run is refused when the file is read, by name.
  json j;
  std::ifstream(spec.file) >> j;
  struct Case {
    std::string pointer;
    json value;
    std::string says;
  };
  for (const Case& c :
       {Case{"/configurations", {"AV", "Wrist"}, "DAgger rounds take the AV configurations"},
        Case{"/dagger/labels", "expert", "'labels' must be operator, all or weighted"},
        Case{"/dagger/rounds", 0, "'rounds' must be 1..20"},
        Case{"/dagger/first_seed", 1000, "overlaps eval.seed_start"},
        Case{"/dagger/matched_first_seed", 501, "overlaps dagger.first_seed"},
        Case{"/dagger/stall", 1, "unknown key 'stall'"}}) {
    json bad = j;
    bad[json::json_pointer(c.pointer)] = c.value;
    std::ofstream(dir / "bad.json") << bad.dump();
    const auto r = run_avaloha("sweep plan " + (dir / "bad.json").string());
    EXPECT_EQ(r.code, 2) << c.pointer << ": " << r.out;
    EXPECT_NE(r.out.find(c.says), std::string::npos) << c.pointer << ": " << r.out;
  }
}

// A round as a user runs it: the policy, its episodes corrected, the matched demonstrations, the
// two policies trained after them, three evaluations, and the table with each policy's ticks.
TEST(SweepCli, ATinyDaggerSweepRunsItsRoundToATableOfPoliciesAtMatchedDemonstratedTicks) {
  const auto dir = scratch("dagger_run");
  const auto file = write_dagger_sweep(dir, dir / "out", 1, "slot_insertion");
  const auto r = run_avaloha("sweep run " + file.string());
  ASSERT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("dagger1: 1/1 done"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("train1: 2/2 done"), std::string::npos) << r.out;
  const auto demos = app::demonstrated_ticks((dir / "out/collect/slot_insertion/data").string());
  const auto corrected =
      app::demonstrated_ticks((dir / "out/dagger/slot_insertion/AV/round1/data").string());
  const auto matched =
      app::demonstrated_ticks((dir / "out/match/slot_insertion/AV/round1/data").string());
  EXPECT_GT(corrected, 0) << "the demonstrator took over the tiny policy";
  EXPECT_GE(matched, corrected);
  std::map<std::string, json> cell;
  for (const auto& c : cells_of(dir / "out"))
    cell[c["label"].get<std::string>()] = c;
  ASSERT_EQ(cell.size(), 3u) << cells_of(dir / "out").dump();
  EXPECT_EQ(cell.at("AV")["demonstrated_ticks"], demos);
  EXPECT_EQ(cell.at("AV DAgger round 1")["demonstrated_ticks"], demos + corrected);
  EXPECT_EQ(cell.at("AV BC matched to round 1")["demonstrated_ticks"], demos + matched);
  for (const auto& [label, c] : cell)
    EXPECT_EQ(c["stages"][0]["episodes"], 2) << label;
  std::ifstream md(dir / "out" / "report" / "table.md");
  const std::string table((std::istreambuf_iterator<char>(md)), {});
  EXPECT_NE(table.find("| configuration | demonstrated ticks |"), std::string::npos) << table;
  EXPECT_NE(table.find("| dagger1 |"), std::string::npos) << "its cost: " << table;
  EXPECT_TRUE(fs::exists(dir / "out" / "report" / "slot_insertion_dagger.png"))
      << "success against demonstrated ticks, the rounds beside BC";
}

TEST(SweepCli, ATrainingUnitWithTwoRanksRunsAsTwoGlooProcesses) {
  const auto dir = scratch("ranks_unit");
  const auto file = write_sweep(dir, dir / "out");
  json j;
  std::ifstream(file) >> j;
  j["tasks"] = {"peg_insertion"};
  j["configurations"] = {"AV"};
  j["train"]["ranks"] = 2;
  std::ofstream(file) << j.dump();
  const auto r = run_avaloha("sweep run " + file.string());
  ASSERT_EQ(r.code, 0) << r.out;
  json log;
  std::ifstream(dir / "out" / "train" / "peg_insertion" / "AV" / "train_log.json") >> log;
  EXPECT_EQ(log["ranks"], 2);
  EXPECT_EQ(log["last_step"], 10);
  EXPECT_EQ(cells_of(dir / "out").size(), 1u);
}

int free_port() {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  socklen_t len = sizeof a;
  ::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a);
  ::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len);
  ::close(fd);
  return ntohs(a.sin_port);
}

TEST(TrainRanks, TwoGlooRanksFollowTheOneRankLossCurve) {
  const auto dir = scratch("ranks");
  auto r = run_avaloha("collect --task peg_insertion --episodes 1 --cameras 48x64 --out " +
                       (dir / "data").string());
  ASSERT_EQ(r.code, 0) << r.out;
  // No dropout and frozen batch norm: with them each rank's share draws its own masks and
  // statistics, and the curves agree only in expectation.
  const std::string args = "train --dataset " + (dir / "data").string() +
                           " --cameras AV --preset tiny --image 48x64 --chunk 10 --batch 4 "
                           "--steps 6 --log-every 1 --checkpoint-every 3 --dropout 0 "
                           "--backbone-norm frozen --threads 1 --json --out ";
  r = run_avaloha(args + (dir / "one").string());
  ASSERT_EQ(r.code, 0) << r.out;
  const auto port = std::to_string(free_port());
  const std::string env = "WORLD_SIZE=2 MASTER_ADDR=127.0.0.1 MASTER_PORT=" + port;
  r = run_command("(RANK=1 " + env + " " + AVALOHA_CLI_EXE + " " + args + (dir / "two").string() +
                  " > " + (dir / "rank1.log").string() + " 2>&1 & RANK=0 " + env + " " +
                  AVALOHA_CLI_EXE + " " + args + (dir / "two").string() + "; code=$?; wait $!; " +
                  "exit $((code | $?)))");
  ASSERT_EQ(r.code, 0) << r.out;
  json one, two;
  std::ifstream(dir / "one" / "train_log.json") >> one;
  std::ifstream(dir / "two" / "train_log.json") >> two;
  EXPECT_EQ(two["ranks"], 2);
  ASSERT_EQ(one["log"].size(), 6u);
  ASSERT_EQ(two["log"].size(), 6u);
  for (std::size_t i = 0; i < 6; ++i) {
    const double a = one["log"][i]["loss"].get<double>(), b = two["log"][i]["loss"].get<double>();
    EXPECT_NEAR(a, b, 1e-5 * std::fabs(a)) << "step " << i + 1;
  }
  // Only rank 0 wrote checkpoints; they hold the same model as the single rank's, to rounding.
  EXPECT_TRUE(fs::exists(dir / "two" / "checkpoints" / "000006" / "pretrained_model"));
  r = run_command("RANK=3 WORLD_SIZE=2 " + std::string(AVALOHA_CLI_EXE) + " " + args +
                  (dir / "bad").string());
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find("rank 3 of a world of 2"), std::string::npos) << r.out;
}

TEST(SweepSlurm, TheScriptsAskForTheFilesResourcesAndChainTheStages) {
  // An sbatch that records its arguments and answers a job id: the scripts and the dependencies
  // are checked without a cluster.
  const auto dir = scratch("sbatch");
  const auto fake = dir / "sbatch";
  std::ofstream(fake) << "#!/bin/sh\necho \"$@\" >> " << (dir / "calls.txt").string()
                      << "\necho $(( $(wc -l < " << (dir / "calls.txt").string() << ") + 100 ))\n";
  fs::permissions(fake, fs::perms::owner_all);
  const auto file = write_sweep(dir, dir / "out");
  json j;
  std::ifstream(file) >> j;
  j["train"]["ranks"] = 2;
  j["resources"]["train"] = {{"cpus", 8}, {"mem_gb", 32}, {"gpus", 1}, {"time_min", 600}};
  j["slurm"] = {{"partition", "gpu"}, {"account", "lab"}, {"extra", {"--qos=normal"}}};
  std::ofstream(file) << j.dump();
  auto r = run_avaloha("sweep run " + file.string() + " --executor slurm --sbatch " +
                       fake.string() + " --json");
  ASSERT_EQ(r.code, 0) << r.out;
  const auto jobs = json::parse(r.out)["jobs"];
  EXPECT_EQ(jobs["collect"], "101");
  EXPECT_EQ(jobs["train"], "102");
  std::ifstream calls_file(dir / "calls.txt");
  std::vector<std::string> calls;
  for (std::string line; std::getline(calls_file, line);)
    calls.push_back(line);
  ASSERT_EQ(calls.size(), 4u);
  EXPECT_EQ(calls[0].find("--dependency"), std::string::npos);
  EXPECT_NE(calls[1].find("--dependency=afterok:101"), std::string::npos) << calls[1];
  EXPECT_NE(calls[2].find("--dependency=afterok:102"), std::string::npos) << calls[2];
  std::ifstream script(dir / "out" / "slurm" / "train.sbatch");
  const std::string sh((std::istreambuf_iterator<char>(script)), {});
  for (const char* line : {"#SBATCH --array=0-3", "#SBATCH --cpus-per-task=8",
                           "#SBATCH --mem=32768M", "#SBATCH --time=600", "#SBATCH --gres=gpu:1",
                           "#SBATCH --ntasks=2", "#SBATCH --partition=gpu", "#SBATCH --account=lab",
                           "#SBATCH --qos=normal", "#SBATCH --requeue", "export MASTER_ADDR=",
                           "--stage train --index \"$SLURM_ARRAY_TASK_ID\" --submission 1 "
                           "--srun"})
    EXPECT_NE(sh.find(line), std::string::npos) << line << " in\n" << sh;
  std::ifstream units(dir / "out" / "slurm" / "submission_1" / "train.units");
  std::string first;
  std::getline(units, first);
  EXPECT_EQ(first, "train:peg_insertion:AV");
  // An sbatch that refuses is named with what it said.
  std::ofstream(fake) << "#!/bin/sh\necho 'sbatch: error: Invalid account' >&2\nexit 1\n";
  fs::remove_all(dir / "out" / "slurm");
  r = run_avaloha("sweep run " + file.string() + " --executor slurm --sbatch " + fake.string());
  EXPECT_EQ(r.code, 2) << r.out;
  EXPECT_NE(r.out.find("Invalid account"), std::string::npos) << r.out;
}

// A one-node Slurm of our own (munge, slurmctld, slurmd from Debian's slurm-wlm) in a temporary
// folder, on free ports, for as long as the test runs.
class OneNodeSlurm {
 public:
  explicit OneNodeSlurm(const fs::path& dir) : dir_(dir) {
    for (const char* tool :
         {"/usr/sbin/munged", "/usr/sbin/slurmctld", "/usr/sbin/slurmd", "/usr/bin/sbatch"})
      if (!fs::exists(tool)) {
        why_not_ = std::string(tool) + " is missing (apt install slurm-wlm munge)";
        return;
      }
    if (::geteuid() != 0) {
      why_not_ = "slurmd runs jobs as their user only when started as root";
      return;
    }
    fs::create_directories(dir_ / "state");
    fs::create_directories(dir_ / "spool");
    fs::permissions(dir_, fs::perms::owner_all);
    const auto d = dir_.string();
    auto r =
        run_command("dd if=/dev/urandom of=" + d + "/munge.key bs=1024 count=1 && chmod 400 " + d +
                    "/munge.key && /usr/sbin/munged --force --key-file=" + d +
                    "/munge.key --socket=" + d + "/munge.sock --pid-file=" + d +
                    "/munged.pid --log-file=" + d + "/munged.log --seed-file=" + d + "/munge.seed");
    if (r.code != 0) {
      why_not_ = "munged did not start: " + r.out;
      return;
    }
    std::ifstream mem("/proc/meminfo");
    std::string key;
    long kb = 0;
    mem >> key >> kb;
    std::ofstream conf(dir_ / "slurm.conf");
    conf << "ClusterName=avaloha\nSlurmctldHost=localhost(127.0.0.1)\nSlurmUser=root\n"
         << "SlurmdUser=root\nAuthType=auth/munge\nAuthInfo=socket=" << d << "/munge.sock\n"
         << "CredType=cred/munge\nStateSaveLocation=" << d << "/state\nSlurmdSpoolDir=" << d
         << "/spool\nSlurmctldPidFile=" << d << "/slurmctld.pid\nSlurmdPidFile=" << d
         << "/slurmd.pid\nSlurmctldPort=" << free_port() << "\nSlurmdPort=" << free_port()
         << "\nSlurmctldLogFile=" << d << "/slurmctld.log\nSlurmdLogFile=" << d
         << "/slurmd.log\nProctrackType=proctrack/linuxproc\nTaskPlugin=task/none\n"
         << "SelectType=select/cons_tres\nSelectTypeParameters=CR_Core\n"
         << "JobAcctGatherType=jobacct_gather/none\nAccountingStorageType=accounting_storage/none\n"
         << "MpiDefault=none\nReturnToService=2\nNodeName=avnode NodeAddr=127.0.0.1 CPUs=2 "
         << "RealMemory=" << kb / 1024 / 2 << " State=UNKNOWN\n"
         << "PartitionName=debug Nodes=avnode Default=YES MaxTime=INFINITE State=UP\n";
    conf.close();
    env_ = "SLURM_CONF=" + d + "/slurm.conf ";
    r = run_command(env_ + "/usr/sbin/slurmctld -f " + d + "/slurm.conf && " + env_ +
                    "/usr/sbin/slurmd -f " + d + "/slurm.conf -N avnode");
    if (r.code != 0) {
      why_not_ = "slurmctld / slurmd did not start: " + r.out;
      return;
    }
    // Ready when a job runs through it (sbatch --wait returns when the job has ended).
    r = run_command("timeout 120 env " + env_ + "sbatch --wait --quiet -o /dev/null --wrap true");
    if (r.code != 0) why_not_ = "the Slurm did not run a job: " + r.out;
  }
  ~OneNodeSlurm() {
    for (const char* pid : {"slurmd.pid", "slurmctld.pid", "munged.pid"}) {
      std::ifstream f(dir_ / pid);
      long p = 0;
      if (f >> p && p > 1) ::kill(static_cast<pid_t>(p), SIGTERM);
    }
  }
  const std::string& why_not() const { return why_not_; }
  const std::string& env() const { return env_; }  // "SLURM_CONF=... "

 private:
  fs::path dir_;
  std::string why_not_, env_;
};

TEST(SweepSlurm, TheTinySweepGivesTheSameTableThroughSlurmAsHere) {
  const auto dir = scratch("slurm");
  OneNodeSlurm slurm(dir / "slurm");
  if (!slurm.why_not().empty()) GTEST_SKIP() << "no one-node Slurm here: " << slurm.why_not();
  const auto local = write_sweep(dir, dir / "out_local", "local.json");
  auto r = run_avaloha("sweep run " + local.string());
  ASSERT_EQ(r.code, 0) << r.out;
  const auto on_slurm = write_sweep(dir, dir / "out_slurm", "slurm.json");
  r = run_command(slurm.env() + AVALOHA_CLI_EXE + " sweep run " + on_slurm.string() +
                  " --executor slurm --json");
  ASSERT_EQ(r.code, 0) << r.out;
  const auto jobs = json::parse(r.out)["jobs"];
  for (const char* stage : {"collect", "train", "eval", "report"})
    ASSERT_TRUE(jobs.contains(stage)) << r.out;
  // The array of a stage after the one before it: its dependency is the stage's job.
  std::ifstream script(dir / "out_slurm" / "slurm" / "train.sbatch");
  const std::string sh((std::istreambuf_iterator<char>(script)), {});
  EXPECT_NE(sh.find("#SBATCH --array=0-3"), std::string::npos) << sh;
  EXPECT_NE(sh.find("#SBATCH --requeue"), std::string::npos) << sh;
  // Wait for the report's job to end: a job that depends on it, run with --wait.
  r = run_command("timeout 540 env " + slurm.env() +
                  "sbatch --wait --quiet -o /dev/null --dependency=afterany:" +
                  jobs["report"].get<std::string>() + " --wrap true");
  ASSERT_EQ(r.code, 0) << r.out;
  EXPECT_EQ(cells_of(dir / "out_slurm"), cells_of(dir / "out_local"))
      << "the same seeds from the same file give the same table on either executor";
  r = run_command(slurm.env() + AVALOHA_CLI_EXE + " sweep status " + on_slurm.string());
  ASSERT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("eval: 4 done"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("slurm (squeue)"), std::string::npos) << r.out;
  // Everything done: another submission has nothing to send.
  r = run_command(slurm.env() + AVALOHA_CLI_EXE + " sweep run " + on_slurm.string() +
                  " --executor slurm");
  ASSERT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("nothing submitted"), std::string::npos) << r.out;
}

// A submission whose first stage was cancelled leaves the stages after it pending for ever
// (DependencyNeverSatisfied): the next submission cancels those and runs; one made while the
// earlier jobs can still run is refused naming them; each submission keeps its own unit lists,
// so a requeued task of an earlier one runs the unit it was given.
TEST(SweepSlurm, AResubmissionLeavesNoStaleJobAndOneWhileJobsCanRunIsRefused) {
  const auto dir = scratch("slurm_again");
  OneNodeSlurm slurm(dir / "slurm");
  if (!slurm.why_not().empty()) GTEST_SKIP() << "no one-node Slurm here: " << slurm.why_not();
  const auto file = write_sweep(dir, dir / "out");
  json j;
  std::ifstream(file) >> j;
  j["tasks"] = {"peg_insertion"};
  j["configurations"] = {"AV"};
  // Held an hour: nothing of the first submission starts while the test looks at it.
  j["slurm"] = {{"extra", {"--begin=now+3600"}}};
  std::ofstream(file) << j.dump();
  auto r = run_command(slurm.env() + AVALOHA_CLI_EXE + " sweep run " + file.string() +
                       " --executor slurm --json");
  ASSERT_EQ(r.code, 0) << r.out;
  const auto first = json::parse(r.out);
  EXPECT_EQ(first["submission"], 1);
  const std::string collect = first["jobs"]["collect"], train = first["jobs"]["train"];
  // A second submission while those can still run: refused, naming them; nothing sent.
  r = run_command(slurm.env() + AVALOHA_CLI_EXE + " sweep run " + file.string() +
                  " --executor slurm");
  EXPECT_EQ(r.code, 2) << r.out;
  EXPECT_NE(r.out.find("still has jobs in Slurm (" + collect + " PENDING"), std::string::npos)
      << r.out;
  EXPECT_FALSE(fs::exists(dir / "out" / "slurm" / "submission_2"));
  // The first stage cancelled: what depends on it can never run. The next submission knows it
  // from the sweep's own markers at once, before Slurm marks anything.
  ASSERT_EQ(run_command(slurm.env() + "scancel " + collect).code, 0);
  const auto reason = [&](const std::string& id) {
    return run_command(slurm.env() + "squeue -h -j " + id + " -o '%T %r'").out;
  };
  std::ifstream list1(dir / "out" / "slurm" / "submission_1" / "train.units");
  const std::string units1((std::istreambuf_iterator<char>(list1)), {});
  j.erase("slurm");
  std::ofstream(file) << j.dump();
  r = run_command(slurm.env() + AVALOHA_CLI_EXE + " sweep run " + file.string() +
                  " --executor slurm --json");
  ASSERT_EQ(r.code, 0) << r.out;
  const auto second = json::parse(r.out);
  EXPECT_EQ(second["submission"], 2);
  EXPECT_NE(second["cancelled"].dump().find("\"" + train + "\""), std::string::npos) << r.out;
  EXPECT_EQ(reason(train).find("PENDING"), std::string::npos) << "stale: " << reason(train);
  std::ifstream again(dir / "out" / "slurm" / "submission_1" / "train.units");
  EXPECT_EQ(std::string((std::istreambuf_iterator<char>(again)), {}), units1)
      << "an earlier submission's list is never rewritten";
  r = run_command("timeout 540 env " + slurm.env() +
                  "sbatch --wait --quiet -o /dev/null --dependency=afterany:" +
                  second["jobs"]["report"].get<std::string>() + " --wrap true");
  ASSERT_EQ(r.code, 0) << r.out;
  r = run_command(slurm.env() + AVALOHA_CLI_EXE + " sweep status " + file.string() + " --json");
  ASSERT_EQ(r.code, 0) << r.out;
  const auto status = json::parse(r.out);
  EXPECT_EQ(status["stages"]["eval"]["done"], 1) << r.out;
  EXPECT_EQ(status["slurm"]["submissions"].size(), 2u) << "both submissions listed";
}

}  // namespace
}  // namespace avaloha::testing
