// `avaloha bringup` of the 7-DoF AV arm against firmware-sim, non-interactive, as a script runs it:
// a replacement servo at factory settings, the former gripper servo, hand moves for zero and
// directions, a sweep into a current spike, the camera check, faults; then the host loop's
// DxlArm loads the calibration file it wrote.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <future>
#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>
#include <thread>

#include "app/bringup.hpp"
#include "app/config_error.hpp"
#include "hal/dxl_arm.hpp"
#include "protocol/control_table.hpp"
#include "protocol/units.hpp"
#include "support/fwsim_fixture.hpp"
#include "support/run_cli.hpp"
#include "support/scratch.hpp"

namespace avaloha::testing {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;
namespace rg = protocol::reg;

std::vector<fs::path>& made_dirs() {
  static std::vector<fs::path> dirs;
  return dirs;
}

fs::path fresh_dir(const std::string& name) {
  auto d = avaloha::testing::scratch(name);
  made_dirs().push_back(d);
  return d;
}

json read_json(const fs::path& p) {
  std::ifstream in(p);
  json j;
  in >> j;
  return j;
}

// A register read straight off the bus, bypassing the tool under test.
std::int64_t read_register(const std::string& pty, std::uint8_t id, std::uint16_t address,
                           std::uint8_t size, std::uint32_t baud = 1000000) {
  hal::BusConfig cfg;
  cfg.path = pty;
  cfg.baud = baud;
  cfg.timing.margin = std::chrono::milliseconds(200);  // as run_avaloha's bus commands get
  cfg.timing.return_delay = std::chrono::microseconds(508);
  auto bus = hal::DxlBus::open(cfg);
  if (!bus) return -1;
  const auto r = bus->read(id, address, size);
  if (!r.ok()) return -1;
  std::int64_t v = 0;
  for (int i = size - 1; i >= 0; --i)
    v = (v << 8) | r.data[i];
  return size == 4 ? static_cast<std::int32_t>(v) : v;
}

// A side-by-side stereo clip (ZED VGA mode 1344x376) or a mono one, as a recorded stand-in.
std::string write_clip(const fs::path& dir, int width, int height, bool stereo) {
  const auto path = (dir / (stereo ? "zed_sbs.avi" : "mono.avi")).string();
  cv::VideoWriter w(path, cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), 30, {width, height});
  for (int f = 0; f < 20; ++f) {
    cv::Mat img(height, width, CV_8UC3, cv::Scalar(40, 40, 40));
    const int eye = stereo ? width / 2 : width;
    for (int e = 0; e < (stereo ? 2 : 1); ++e)  // the right eye sees the box 30 px further left
      cv::rectangle(img, {e * eye + 100 + 2 * f - 30 * e, 80},
                    {e * eye + 260 + 2 * f - 30 * e, 250}, cv::Scalar(20, 200, 240), -1);
    w.write(img);
  }
  return path;
}

Run bringup(const std::string& pty, const fs::path& out, const std::string& args) {
  return run_avaloha("bringup --port " + pty + " --out " + out.string() +
                     " --non-interactive --margin-ms 50 " + args);
}

class Bringup : public ::testing::Test {
 protected:
  // A passing test leaves nothing in /tmp; a failing one keeps its folders to look at.
  void TearDown() override {
    sim_.reset();
    if (!HasFailure())
      for (const auto& d : made_dirs())
        fs::remove_all(d);
    made_dirs().clear();
  }
  // Through a stable link, as udev gives on the robot: a replugged pty gets a new number.
  void start(std::vector<std::string> args) {
    const auto links = fresh_dir("links");
    args.insert(args.end(), {"--link-dir", links.string()});
    sim_ = start_fwsim(args);
    ASSERT_TRUE(sim_);
    pty_ = (links / "ttyDXL_puppet_middle").string();
  }
  void hand(int id, int physical) {
    const auto a =
        sim_->command("hand puppet_middle " + std::to_string(id) + " " + std::to_string(physical));
    ASSERT_EQ(a.rfind("ok", 0), 0u) << a;
  }
  std::unique_ptr<app::FirmwareSimProcess> sim_;
  std::string pty_;
};

TEST_F(Bringup, FullBringUpFromAFactoryServoEndsWithACalibrationTheHostLoopLoads) {
  // wrist_2 (ID 8) was replaced: the new servo sits at ID 1, 57600 bps, RDT 250. The pan servo
  // (ID 9) was the gripper: current-based position mode, ALOHA's low current limit. The bracket
  // stops the pan at tick 3000 (a current spike there).
  start({"--bus", "puppet_middle=av7,factory=8", "--fault", "load puppet_middle 9 700 3000 4095"});
  for (const char* w : {"operating_mode 5", "current_limit 200"}) {
    const auto r =
        run_avaloha("dxl write --port " + pty_ + " --id 9 " + w + " --override-safety-register");
    ASSERT_EQ(r.code, 0) << w << ": " << r.out;
  }
  const auto out = fresh_dir("full");

  auto r = bringup(pty_, out, "--steps discover,configure --yes");
  ASSERT_EQ(r.code, 0) << r.out;
  auto state = read_json(out / "bringup.json");
  ASSERT_EQ(state["steps"]["discover"]["moved"].size(), 1u) << state.dump(1);
  EXPECT_EQ(state["steps"]["discover"]["moved"][0]["from_id"], 1);
  EXPECT_EQ(state["steps"]["discover"]["moved"][0]["from_baud"], 57600);
  EXPECT_EQ(state["steps"]["discover"]["moved"][0]["to_id"], 8);
  EXPECT_EQ(read_register(pty_, 8, rg::kModelNumber, 2), 1020);  // XM430-W350, now at 1 Mbps
  EXPECT_EQ(read_register(pty_, 8, rg::kReturnDelayTime, 1), 0);
  EXPECT_EQ(read_register(pty_, 8, rg::kVelocityLimit, 4), 131);
  EXPECT_EQ(read_register(pty_, 1, rg::kModelNumber, 2, 57600), -1)
      << "nothing left at the factory baud";
  EXPECT_EQ(read_register(pty_, 9, rg::kOperatingMode, 1), 3);
  EXPECT_EQ(read_register(pty_, 9, rg::kCurrentLimit, 2), 1193);
  EXPECT_EQ(read_register(pty_, 9, rg::kDriveMode, 1), 0);
  EXPECT_EQ(read_register(pty_, 7, rg::kMinPositionLimit, 4), 830);
  EXPECT_EQ(state["steps"]["configure"]["shadows"].size(), 2u);

  // Running it again changes nothing.
  r = bringup(pty_, out, "--steps discover,configure");
  EXPECT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("nothing to change"), std::string::npos) << r.out;

  // Zero: the operator holds the arm at the reference pose, a few ticks off nominal.
  hand(1, 2048 + 30);  // waist
  hand(9, 2048 + 15);  // pan
  r = bringup(pty_, out, "--steps zero --yes");
  ASSERT_EQ(r.code, 0) << r.out;
  auto cal = read_json(out / "calibration.json");
  EXPECT_NEAR(cal["joints"]["waist"]["offset"].get<double>(), -30 * protocol::kRadPerTick, 1e-9);
  EXPECT_NEAR(cal["joints"]["wrist_3"]["offset"].get<double>(), -15 * protocol::kRadPerTick, 1e-9);

  // Directions: the operator turns each joint its positive way; the elbow was assembled the
  // other way round (its encoder runs backwards), the waist is left where it is.
  // The elbow master has the reverse drive mode: a physical +200 reads -200; its shadow (no
  // reverse bit) turns with it.
  hand(4, 2048 + 200);
  hand(5, 4096 - (2048 + 200));
  hand(9, 2048 + 15 + 300);  // pan, right way
  r = bringup(pty_, out, "--steps directions --yes");
  ASSERT_EQ(r.code, 0) << r.out;
  cal = read_json(out / "calibration.json");
  EXPECT_EQ(cal["joints"]["elbow"]["direction"], -1);
  EXPECT_EQ(cal["joints"]["wrist_3"]["direction"], 1);
  EXPECT_EQ(cal["joints"]["waist"]["direction"], 1);
  state = read_json(out / "bringup.json");
  EXPECT_FALSE(state["steps"]["directions"]["joints"]["waist"]["checked"].get<bool>());

  // The sweep of the pan meets the bracket, stops there and narrows the limit; the camera check
  // reads a recorded side-by-side clip; write produces the file and the report.
  const auto clip = write_clip(out, 1344, 376, true);
  r = bringup(pty_, out,
              "--steps sweep,camera,write --yes --sweep-joints wrist_3 --sweep-speed-deg-s 90 "
              "--sweep-range-deg 120 --camera " +
                  clip);
  ASSERT_EQ(r.code, 0) << r.out;
  const auto max_limit = read_register(pty_, 9, rg::kMaxPositionLimit, 4);
  EXPECT_GT(max_limit, 2900);
  EXPECT_LT(max_limit, 3000);
  EXPECT_EQ(read_register(pty_, 9, rg::kTorqueEnable, 1), 1) << "the arm is left holding";
  cal = read_json(out / "calibration.json");
  EXPECT_EQ(cal["joints"]["wrist_3"]["max_position"], max_limit);
  state = read_json(out / "bringup.json");
  const auto& sweep = state["steps"]["sweep"]["joints"][0];
  EXPECT_GT(sweep["peak_current_ma"].get<double>(), 900.0);
  EXPECT_GT(sweep["samples"].size(), 20u);
  EXPECT_TRUE(fs::exists(out / "sweep_wrist_3.png"));
  EXPECT_EQ(state["steps"]["camera"]["width"], 1344);
  EXPECT_GT(state["steps"]["camera"]["left_right_mean_abs_diff"].get<double>(), 0.5);
  EXPECT_TRUE(fs::exists(out / "report.md"));

  // The host loop's arm loads the file: narrowed limit, offsets and directions applied.
  hal::DxlArmConfig c;
  c.name = "middle";
  c.bus.path = pty_;
  c.bus.timing.margin = std::chrono::milliseconds(50);
  c.calibration = hal::load_calibration((out / "calibration.json").string());
  hal::DxlArm arm(c);
  ASSERT_TRUE(arm.configure()) << arm.why();
  double lo = 0, hi = 0;
  arm.limits(6, lo, hi);
  EXPECT_NEAR(
      hi,
      (max_limit - 2048) * protocol::kRadPerTick + cal["joints"]["wrist_3"]["offset"].get<double>(),
      1e-9);
  hal::JointState js;
  ASSERT_EQ(arm.read(js), hal::IoStatus::kOk);
  EXPECT_NEAR(js.position[0], 0.0, 1e-9) << "the waist still sits at the zero pose";
  EXPECT_NEAR(js.position[2], 200 * protocol::kRadPerTick, 1e-9)
      << "the elbow, turned its positive way by hand, reads positive";
  arm.deactivate();
}

TEST_F(Bringup, AMissingServoStopsDiscoveryNamingItAndWritesNothing) {
  start({"--bus", "puppet_middle=av7,factory=8", "--fault", "silence puppet_middle 7"});
  const auto out = fresh_dir("missing");
  const auto r = bringup(pty_, out, "--steps discover,configure --yes --bauds 1000000,57600");
  EXPECT_EQ(r.code, 1) << r.out;
  EXPECT_NE(r.out.find("ID 7 (wrist_1)"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("scanning once more"), std::string::npos)
      << "wrist_1, an XM540, is empty and no XM540 answers elsewhere: looked for twice";
  EXPECT_NE(r.out.find("Nothing was written"), std::string::npos) << r.out;
  EXPECT_EQ(read_json(out / "bringup.json")["written"].size(), 0u);
  EXPECT_EQ(read_register(pty_, 1, rg::kModelNumber, 2, 57600), 1020)
      << "the factory servo was not touched";
}

// The scan's fifth reply is ID 2's ping (each servo found: its ping, then three reads): lost, it
// makes the shoulder look missing, and a second look finds it where it belongs.
TEST_F(Bringup, ALostPingReplyIsLookedForAgainBeforeAServoIsCalledMissing) {
  start({"--bus", "puppet_middle=av7", "--fault", "drop puppet_middle 1 after=4"});
  const auto out = fresh_dir("lost_ping");
  const auto r = bringup(pty_, out, "--steps discover --yes --bauds 1000000,57600");
  EXPECT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("scanning once more"), std::string::npos) << r.out;
  EXPECT_EQ(r.out.find("missing"), std::string::npos) << r.out;
  const auto found = read_json(out / "bringup.json")["steps"]["discover"]["found"];
  ASSERT_EQ(found.size(), 9u) << found.dump();
  for (std::size_t i = 0; i < found.size(); ++i)
    EXPECT_EQ(found[i]["id"], static_cast<int>(i) + 1) << "listed in scan order, once each";
  EXPECT_EQ(read_json(out / "bringup.json")["written"].size(), 0u);
}

TEST_F(Bringup, AServoErrorStopsConfigureBeforeAnyWrite) {
  start({"--bus", "puppet_middle=av7", "--fault", "hwerror puppet_middle 8 overload"});
  ASSERT_EQ(run_avaloha("dxl write --port " + pty_ +
                        " --id 9 operating_mode 5 --override-safety-register")
                .code,
            0);
  const auto out = fresh_dir("hwerror");
  const auto r = bringup(pty_, out, "--steps discover,configure --yes --bauds 1000000,57600");
  EXPECT_EQ(r.code, 1) << r.out;
  EXPECT_NE(r.out.find("ID 8 (wrist_2) reports a hardware error: overload"), std::string::npos)
      << r.out;
  EXPECT_EQ(read_register(pty_, 9, rg::kOperatingMode, 1), 5) << "nothing further was written";
}

TEST_F(Bringup, WithoutYesAChangeIsShownAndNotWritten) {
  start({"--bus", "puppet_middle=av7"});
  ASSERT_EQ(run_avaloha("dxl write --port " + pty_ +
                        " --id 9 operating_mode 5 --override-safety-register")
                .code,
            0);
  const auto out = fresh_dir("noyes");
  auto r = bringup(pty_, out, "--steps configure");
  EXPECT_EQ(r.code, 3) << r.out;
  EXPECT_NE(r.out.find("operating_mode 5 -> 3"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("--yes"), std::string::npos) << r.out;
  EXPECT_EQ(read_register(pty_, 9, rg::kOperatingMode, 1), 5);
  r = bringup(pty_, out, "--steps configure --yes --dry-run");
  EXPECT_EQ(r.code, 3) << r.out;
  EXPECT_EQ(read_register(pty_, 9, rg::kOperatingMode, 1), 5);
}

// The library with an operator that is not a terminal (as a page would be): it sees the plan, and
// its answer decides whether anything is written.
class ScriptedOperator final : public app::Operator {
 public:
  explicit ScriptedOperator(bool answer) : answer_(answer) {}
  void say(const std::string& line) override { said += line + "\n"; }
  bool confirm(const std::string& question) override {
    asked.push_back(question);
    return answer_;
  }
  void wait(const std::string& what) override { said += "(waited: " + what + ")\n"; }
  bool interactive() const override { return true; }
  bool stop_requested() const override { return false; }
  std::string said;
  std::vector<std::string> asked;

 private:
  bool answer_;
};

TEST_F(Bringup, TheLibraryShowsItsPlanToAnyOperatorAndWritesOnlyWhatItApproves) {
  start({"--bus", "puppet_middle=av7"});
  ASSERT_EQ(run_avaloha("dxl write --port " + pty_ +
                        " --id 9 operating_mode 5 --override-safety-register")
                .code,
            0);
  app::BringupOptions o;
  o.bus.port = pty_;
  o.bus.margin_ms = 50;
  o.out = fresh_dir("library").string();
  o.steps = "configure";
  ScriptedOperator no(false);
  auto r = app::run_bringup(o, no);
  EXPECT_EQ(r.exit_code, 3) << no.said;
  EXPECT_EQ(r.stopped_at, "configure");
  EXPECT_NE(no.said.find("operating_mode 5 -> 3"), std::string::npos) << no.said;
  ASSERT_EQ(no.asked.size(), 1u);
  EXPECT_EQ(read_register(pty_, 9, rg::kOperatingMode, 1), 5) << "a no writes nothing";
  ScriptedOperator yes(true);
  r = app::run_bringup(o, yes);
  EXPECT_EQ(r.exit_code, 0) << r.why << "\n" << yes.said;
  EXPECT_EQ(read_register(pty_, 9, rg::kOperatingMode, 1), 3);
  EXPECT_TRUE(r.summary["steps"]["configure"]["done"].get<bool>());
  EXPECT_THROW(app::bringup_steps("discover,calibrate"), app::ConfigError);
}

// Asks firmware-sim's status (its stdin, not the bus) until `holds` is true of one of its buses,
// at most `bound`; whether it came true.
template <class Pred>
bool until_bus_status(app::FirmwareSimProcess& sim, std::chrono::seconds bound, Pred holds) {
  for (const auto deadline = std::chrono::steady_clock::now() + bound;
       std::chrono::steady_clock::now() < deadline;) {
    const auto st = json::parse(sim.command("status"), nullptr, false);
    if (!st.is_discarded() && st.contains("status"))
      for (const auto& bus : st["status"])
        if (holds(bus)) return true;
    std::this_thread::yield();
  }
  return false;
}

TEST_F(Bringup, ThePortGoingAwayMidSweepStopsWithAClearMessage) {
  start({"--bus", "puppet_middle=av7"});
  const auto out = fresh_dir("unplug");
  auto sweep = std::async(std::launch::async, [&] {
    return bringup(pty_, out, "--steps sweep --yes --sweep-joints wrist_2 --sweep-speed-deg-s 20");
  });
  // Unplugged once the sweep is under way: the wrist servo (8) has torque and a goal away from
  // where it started (what firmware-sim reports), however long the start took on a busy machine.
  int first_goal = -1;
  const bool moving = until_bus_status(*sim_, std::chrono::seconds(120), [&](const json& bus) {
    for (const auto& sv : bus.value("servos", json::array()))
      if (sv.value("id", 0) == 8 && sv.value("torque", false)) {
        const int goal = sv.value("goal", 0);
        if (first_goal < 0) first_goal = goal;
        if (std::abs(goal - first_goal) > 20) return true;
      }
    return false;
  });
  ASSERT_TRUE(moving) << "the sweep never moved the wrist";
  ASSERT_EQ(sim_->command("unplug puppet_middle").rfind("ok", 0), 0u);
  const auto r = sweep.get();
  EXPECT_EQ(r.code, 1) << r.out;
  EXPECT_NE(r.out.find("went away"), std::string::npos) << r.out;
  ASSERT_EQ(sim_->command("replug puppet_middle").rfind("ok", 0), 0u);
  // The adapter is back when firmware-sim says the bus is plugged again.
  const bool plugged = until_bus_status(*sim_, std::chrono::seconds(30), [](const json& bus) {
    return bus.value("name", "") == "puppet_middle" && bus.value("plugged", false);
  });
  ASSERT_TRUE(plugged) << "the bus was not replugged";
  EXPECT_EQ(read_register(pty_, 8, rg::kMaxPositionLimit, 4), 4095) << "no limit was narrowed";
  EXPECT_EQ(read_json(out / "bringup.json")["stopped"]["step"], "sweep");
}

TEST_F(Bringup, AMonoCameraIsNotTakenForTheZed) {
  start({"--bus", "puppet_middle=av7"});
  const auto out = fresh_dir("mono");
  const auto clip = write_clip(out, 1280, 720, false);
  const auto r = bringup(pty_, out, "--steps camera --camera " + clip);
  EXPECT_EQ(r.code, 1) << r.out;
  EXPECT_NE(r.out.find("1280x720, not a ZED side-by-side mode"), std::string::npos) << r.out;
}

TEST(BringupCli, BadFlagsAreNamed) {
  auto r = run_avaloha("bringup --port /dev/null --steps discover,calibrate");
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find("unknown step 'calibrate'"), std::string::npos) << r.out;
  r = run_avaloha("bringup --port /dev/null --layout ur5");
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find("--layout 'ur5'"), std::string::npos) << r.out;
  r = run_avaloha("bringup --port /nonexistent/tty --steps discover --out /tmp/avaloha_bu_bad");
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.out.find("/nonexistent/tty"), std::string::npos) << r.out;
}

}  // namespace
}  // namespace avaloha::testing
