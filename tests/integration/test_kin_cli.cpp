// `avaloha kin fk|ik|chains` as a user runs them.
#include <gtest/gtest.h>

#include <cmath>
#include <nlohmann/json.hpp>
#include <string>

#include "support/run_cli.hpp"

namespace {

using avaloha::testing::Run;
using json = nlohmann::json;

Run avaloha(const std::string& args) {
  return avaloha::testing::run_avaloha(args);
}

json parse(const Run& r) {
  return json::parse(r.out.substr(r.out.find('{')));
}

std::string csv(const json& v) {
  std::string s;
  for (const auto& x : v) {
    char buf[40];
    std::snprintf(buf, sizeof buf, "%.17g", x.get<double>());
    s += (s.empty() ? "" : ",") + std::string(buf);
  }
  return s;
}

// avaloha_facts.md 1.4: at q = 0 the ZED centre is at (0.47199, -0.000161, 0.49505) in the AV
// arm's base frame; the base sits at (0, -0.513, 0.02), turned 1.5707 rad about z (the authors'
// rounded quarter turn, which moves the camera 5e-5 m sideways).
TEST(KinCli, FkOfTheAvArmAtZeroMatchesTheFactsDerivation) {
  const auto r = avaloha("kin fk --arm middle --q 0,0,0,0,0,0,0 --json");
  ASSERT_EQ(r.code, 0) << r.out;
  const auto j = parse(r);
  ASSERT_EQ(j["frames"][0]["name"], "middle_zed_camera_center");
  const auto& p = j["frames"][0]["pos"];
  EXPECT_NEAR(p[0].get<double>(), 0.000161, 1e-4);
  EXPECT_NEAR(p[1].get<double>(), -0.513 + 0.47199, 1e-5);
  EXPECT_NEAR(p[2].get<double>(), 0.02 + 0.49505, 1e-5);
  EXPECT_EQ(j["frames"].size(), 5u);  // centre, two eye sites, two eye cameras
}

TEST(KinCli, IkFindsJointsWhoseFkIsTheTarget) {
  for (const std::string arm : {"left", "middle"}) {
    const std::string q =
        arm == "left" ? "0.2,-0.3,0.9,0.1,-0.6,0.3" : "0.1,-0.6,0.7,0.1,0.6,-0.2,0.3";
    const auto fk = parse(avaloha("kin fk --arm " + arm + " --q " + q + " --json"));
    const auto& ee = fk["frames"][0];
    const auto r = avaloha("kin ik --arm " + arm + " --pos " + csv(ee["pos"]) + " --quat " +
                           csv(ee["quat"]) + " --json");
    ASSERT_EQ(r.code, 0) << r.out;
    const auto j = parse(r);
    EXPECT_TRUE(j["status"]["converged"].get<bool>());
    EXPECT_LT(j["status"]["pos_residual_m"].get<double>(), 1e-3);
    const auto back = parse(avaloha("kin fk --arm " + arm + " --q " + csv(j["q"]) + " --json"));
    for (int i = 0; i < 3; ++i)
      EXPECT_NEAR(back["frames"][0]["pos"][i].get<double>(), ee["pos"][i].get<double>(), 1e-3)
          << arm;
  }
}

TEST(KinCli, LookAtTurnsTheCameraOntoThePoint) {
  const auto r = avaloha("kin ik --arm middle --look-at 0.1,0.0,0.05 --distance 0.3 --json");
  ASSERT_EQ(r.code, 0) << r.out;
  const auto j = parse(r);
  const auto& rot = j["reached"]["rot"];
  const auto& pos = j["reached"]["pos"];
  const double d[3] = {0.1 - pos[0].get<double>(), 0.0 - pos[1].get<double>(),
                       0.05 - pos[2].get<double>()};
  const double n = std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
  const double cos_off = (rot[0][0].get<double>() * d[0] + rot[1][0].get<double>() * d[1] +
                          rot[2][0].get<double>() * d[2]) /
                         n;
  EXPECT_GT(cos_off, std::cos(0.01));
  EXPECT_NEAR(n, 0.3, 2e-3);
}

TEST(KinCli, UnreachableTargetExitsOneWithTheClosestAnswer) {
  const auto r = avaloha("kin ik --arm middle --pos 0,0,3 --restarts 2 --json");
  EXPECT_EQ(r.code, 1) << r.out;
  const auto j = parse(r);
  EXPECT_FALSE(j["status"]["converged"].get<bool>());
  EXPECT_GT(j["status"]["pos_residual_m"].get<double>(), 1.0);
  for (const auto& v : j["q"])
    EXPECT_TRUE(std::isfinite(v.get<double>()));
}

TEST(KinCli, BadInputNamesTheFlagAndExitsTwo) {
  struct Case {
    std::string args, says;
  };
  for (const Case& c :
       {Case{"kin fk --arm left --q 1,2", "6 joints"},
        Case{"kin fk --arm left --q 0,0,nan,0,0,0", "not a finite number"},
        Case{"kin fk --arm left --q 0,5,0,0,0,0", "left_shoulder"},
        Case{"kin ik --arm middle", "give a target"},
        Case{"kin ik --arm middle --pos 0,0", "3 values"},
        Case{"kin ik --arm middle --look-at 0,0,0 --distance 0", "--distance"},
        Case{"kin ik --arm middle --pos 0,0,0.3 --frame nose", "--frame nose"},
        Case{"kin ik --arm middle --pos 0,0,0.3 --solver grad", "AV arm uses dls"}}) {
    const auto r = avaloha(c.args);
    EXPECT_EQ(r.code, 2) << c.args << "\n" << r.out;
    EXPECT_NE(r.out.find(c.says), std::string::npos) << c.args << "\n" << r.out;
  }
  EXPECT_NE(avaloha("kin fk --arm nose").code, 0);
}

TEST(KinCli, ChainsSayWhereTheyCameFrom) {
  const auto r = avaloha("kin chains --json");
  ASSERT_EQ(r.code, 0) << r.out;
  const auto j = parse(r);
  EXPECT_EQ(j["arms"].size(), 3u);
  EXPECT_EQ(j["arms"][2]["joints"].size(), 7u);
  EXPECT_NE(j["chains_from"].get<std::string>().find("sim/models"), std::string::npos);
}

}  // namespace
