// ACT's torch-free parts: the safetensors format with every rule, LeRobot's action queue and its
// temporal ensembler against the original ACT's brute-force average.
#include <gtest/gtest.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <random>

#include "host/act/chunking.hpp"
#include "host/act/lerobot_config.hpp"
#include "host/act/safetensors.hpp"

namespace avaloha::act {
namespace {

namespace fs = std::filesystem;

std::vector<std::uint8_t> file_of(const std::string& header, std::size_t data_bytes) {
  std::vector<std::uint8_t> f(8 + header.size() + data_bytes, 0);
  const std::uint64_t n = header.size();
  for (int i = 0; i < 8; ++i)
    f[i] = static_cast<std::uint8_t>(n >> (8 * i));
  std::memcpy(f.data() + 8, header.data(), header.size());
  return f;
}

std::string error_of(const std::vector<std::uint8_t>& bytes) {
  try {
    SafetensorsFile::parse(bytes, "t.safetensors");
  } catch (const std::runtime_error& e) {
    return e.what();
  }
  return "";
}

TEST(Safetensors, WritesWhatItReadsSortedAlignedAndTagged) {
  const auto path = (fs::temp_directory_path() / "avaloha_st_roundtrip.safetensors").string();
  write_safetensors(
      path,
      {{"b.weight", {2, 3}, {1, 2, 3, 4, 5, 6}}, {"a.bias", {3}, {-1, 0, 1}}, {"scalar", {}, {7}}});
  const auto f = SafetensorsFile::read(path);
  ASSERT_EQ(f.tensors().size(), 3u);
  EXPECT_EQ(f.tensors()[0].name, "a.bias");
  EXPECT_EQ(f.metadata().at("format"), "pt");
  const auto* b = f.find("b.weight");
  ASSERT_NE(b, nullptr);
  EXPECT_EQ(b->shape, (std::vector<std::int64_t>{2, 3}));
  EXPECT_EQ(f.floats(*b), (std::vector<float>{1, 2, 3, 4, 5, 6}));
  EXPECT_EQ(f.floats(*f.find("scalar")), std::vector<float>{7});
  // The header is padded with spaces so the data starts 8-aligned.
  std::ifstream in(path, std::ios::binary);
  std::uint64_t n = 0;
  in.read(reinterpret_cast<char*>(&n), 8);
  EXPECT_EQ((8 + n) % 8, 0u);
  EXPECT_EQ(f.find("missing"), nullptr);
}

TEST(Safetensors, HalfBfloatAndDoubleBecomeFloats) {
  // F16 1.0 = 0x3C00, -2.0 = 0xC000; BF16 1.5 = 0x3FC0; F64 0.25.
  auto f = file_of(R"({"h":{"dtype":"F16","shape":[2],"data_offsets":[0,4]},)"
                   R"("b":{"dtype":"BF16","shape":[1],"data_offsets":[4,6]},)"
                   R"("d":{"dtype":"F64","shape":[1],"data_offsets":[6,14]}})",
                   14);
  const std::size_t at = f.size() - 14;
  const std::uint8_t data[14] = {0x00, 0x3C, 0x00, 0xC0, 0xC0, 0x3F, 0, 0, 0, 0, 0, 0, 0xD0, 0x3F};
  std::memcpy(f.data() + at, data, 14);
  const auto st = SafetensorsFile::parse(f, "mixed");
  EXPECT_EQ(st.floats(*st.find("h")), (std::vector<float>{1.0f, -2.0f}));
  EXPECT_EQ(st.floats(*st.find("b")), std::vector<float>{1.5f});
  EXPECT_EQ(st.floats(*st.find("d")), std::vector<float>{0.25f});
}

TEST(Safetensors, EveryBrokenRuleIsNamed) {
  EXPECT_NE(error_of({1, 2, 3}).find("shorter than its 8-byte"), std::string::npos);
  auto long_header = file_of("{}", 0);
  long_header[0] = 0xFF;
  EXPECT_NE(error_of(long_header).find("runs past the end"), std::string::npos);
  EXPECT_NE(error_of(file_of("[1]", 0)).find("does not start with '{'"), std::string::npos);
  EXPECT_NE(error_of(file_of("{oops", 0)).find("not JSON"), std::string::npos);
  EXPECT_NE(error_of(file_of(R"({"x":{"dtype":"F99","shape":[1],"data_offsets":[0,4]}})", 4))
                .find("unknown dtype 'F99'"),
            std::string::npos);
  EXPECT_NE(error_of(file_of(R"({"x":{"dtype":"F32","shape":[2],"data_offsets":[0,4]}})", 4))
                .find("4 bytes for shape of 2 F32"),
            std::string::npos);
  EXPECT_NE(error_of(file_of(R"({"x":{"dtype":"F32","shape":[1],"data_offsets":[0,8]}})", 4))
                .find("outside the 4-byte buffer"),
            std::string::npos);
  EXPECT_NE(error_of(file_of(R"({"x":{"dtype":"F32","shape":[1],"data_offsets":[0,4]},)"
                             R"("y":{"dtype":"F32","shape":[1],"data_offsets":[2,6]}})",
                             6))
                .find("overlap or hole"),
            std::string::npos);
  EXPECT_NE(error_of(file_of(R"({"x":{"dtype":"F32","shape":[1],"data_offsets":[0,4]}})", 8))
                .find("4 bytes after the last tensor"),
            std::string::npos);
  EXPECT_NE(error_of(file_of(R"({"x":{"dtype":"F32","shape":[1]}})", 4)).find("data_offsets"),
            std::string::npos);
  EXPECT_NE(error_of(file_of(R"({"__metadata__":{"a":1}})", 0)).find("not a string"),
            std::string::npos);
  // Integer statistics (LeRobot's count) read as floats; types without a number meaning do not.
  auto bytes = file_of(
      R"({"i":{"dtype":"I64","shape":[1],"data_offsets":[0,8]},"c":{"dtype":"C64","shape":[1],"data_offsets":[8,16]}})",
      16);
  const std::int64_t count = -1234567;
  std::memcpy(bytes.data() + bytes.size() - 16, &count, 8);
  const auto st = SafetensorsFile::parse(bytes, "ints");
  EXPECT_EQ(st.floats(*st.find("i")), std::vector<float>{-1234567.0f});
  try {
    st.floats(*st.find("c"));
    ADD_FAILURE() << "a C64 tensor read as floats";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("'c' is C64"), std::string::npos) << e.what();
  }
  EXPECT_THROW(SafetensorsFile::read("/nonexistent/model.safetensors"), std::runtime_error);
}

// A folder or a FIFO where the weights should be: named, not "basic_filebuf::underflow", and
// no hang on the FIFO's open.
TEST(Safetensors, AFolderOrAFifoInTheWeightsPlaceIsNamed) {
  const auto dir = fs::temp_directory_path() / ("avaloha_st_special_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir / "model.safetensors");
  ASSERT_EQ(::mkfifo((dir / "fifo.safetensors").c_str(), 0600), 0);
  for (const auto& [name, says] :
       {std::pair<std::string, std::string>{"model.safetensors", "is a folder, not a file"},
        {"fifo.safetensors", "is a FIFO, not a file"}}) {
    const std::string path = (dir / name).string();
    try {
      (void)SafetensorsFile::read(path);
      ADD_FAILURE() << path << " was read";
    } catch (const std::exception& e) {
      EXPECT_EQ(std::string(e.what()).rfind("weights file " + path + " " + says, 0), 0u)
          << e.what();
    }
  }
  fs::remove_all(dir);
}

TEST(Safetensors, AShapeWhoseCountWrapsIsRefusedNotWrapped) {
  // 1099511627779 x 6148912125709385735 wraps to 21 in 64 bits; 21 floats are 84 bytes.
  const std::string h =
      R"({"a":{"dtype":"F32","shape":[1099511627779,6148912125709385735],"data_offsets":[0,84]}})";
  const auto e = error_of(file_of(h, 84));
  EXPECT_NE(e.find("holds more values than the 84-byte buffer"), std::string::npos) << e;
  const std::string zero =
      R"({"a":{"dtype":"F32","shape":[0,6148912125709385735],"data_offsets":[0,0]}})";
  EXPECT_EQ(error_of(file_of(zero, 0)), "") << "an empty tensor is fine whatever its other sizes";
}

TEST(Safetensors, WriterRefusesDuplicatesAndWrongSizes) {
  const auto path = (fs::temp_directory_path() / "avaloha_st_bad.safetensors").string();
  EXPECT_THROW(write_safetensors(path, {{"a", {2}, {1, 2}}, {"a", {2}, {1, 2}}}),
               std::runtime_error);
  EXPECT_THROW(write_safetensors(path, {{"a", {3}, {1, 2}}}), std::runtime_error);
}

TEST(ActionQueue, PlaysTheFirstNActionStepsThenAsksForMore) {
  ActionQueue q(3, 2);
  EXPECT_TRUE(q.empty());
  const std::vector<float> chunk = {0, 0, 1, 1, 2, 2, 3, 3, 4, 4};  // 5 steps of 2
  q.fill(chunk);
  std::vector<float> a(2);
  for (int k = 0; k < 3; ++k) {
    ASSERT_TRUE(q.pop(a));
    EXPECT_EQ(a[0], static_cast<float>(k));
  }
  EXPECT_FALSE(q.pop(a)) << "steps 3 and 4 of the chunk are never played";
}

TEST(TemporalEnsembler, MatchesTheOriginalActAverageOverAllPredictions) {
  const int chunk = 6, dim = 2, steps = 15;
  for (const double m : {0.01, 0.1, 0.0, -0.05}) {
    TemporalEnsembler e(m, chunk, dim);
    EXPECT_DOUBLE_EQ(e.weights()[0], 1.0);
    EXPECT_NEAR(e.weights()[2], std::exp(-2 * m), 1e-15);
    std::mt19937_64 rng(4);
    std::uniform_real_distribution<float> u(-1, 1);
    std::vector<std::vector<float>> chunks;
    for (int t = 0; t < steps; ++t) {
      std::vector<float> c(chunk * dim);
      for (auto& x : c)
        x = u(rng);
      chunks.push_back(c);
      std::vector<float> got(dim);
      e.update(c, got);
      // Original ACT: every chunk s <= t predicted step t at row t - s; oldest first, w_i.
      for (int j = 0; j < dim; ++j) {
        double num = 0, den = 0;
        int i = 0;
        for (int s = std::max(0, t - chunk + 1); s <= t; ++s, ++i) {
          const double w = std::exp(-m * i);
          num += w * chunks[s][(t - s) * dim + j];
          den += w;
        }
        EXPECT_NEAR(got[j], num / den, 1e-5) << "m " << m << " step " << t;
      }
    }
  }
}

// ---- LeRobot's config.json and processor pipelines ---------------------------------------------

nlohmann::json base_config() {
  ActConfig c;
  c.cameras = {"top"};
  return to_lerobot_config(c);
}

TEST(LeRobotConfig, IntTypedFlagsTheSingleCameraKeyAndOurTypeAreRead) {
  auto j = base_config();
  j["replace_final_stride_with_dilation"] = 0;  // LeRobot's config types it as an int
  j["use_vae"] = 1;
  EXPECT_TRUE(from_lerobot_config(j, "config.json").use_vae);
  j["replace_final_stride_with_dilation"] = 1;
  try {
    from_lerobot_config(j, "config.json");
    ADD_FAILURE() << "dilation accepted";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("replace_final_stride_with_dilation is not supported"),
              std::string::npos)
        << e.what();
  }
  j["replace_final_stride_with_dilation"] = 2;
  try {
    from_lerobot_config(j, "config.json");
    ADD_FAILURE() << "2 read as a flag";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(
        std::string(e.what()).find("\"replace_final_stride_with_dilation\" has the wrong type"),
        std::string::npos)
        << e.what();
  }
  j["replace_final_stride_with_dilation"] = false;
  j["input_features"].erase("observation.images.top");
  j["input_features"]["observation.image"] = {{"type", "VISUAL"}, {"shape", {3, 96, 128}}};
  const auto c = from_lerobot_config(j, "config.json");
  ASSERT_EQ(c.cameras, std::vector<std::string>{"observation.image"});
  EXPECT_EQ(camera_feature_key(c.cameras[0]), "observation.image");
  EXPECT_EQ(camera_feature_key("zed_cam_left"), "observation.images.zed_cam_left");
  EXPECT_TRUE(to_lerobot_config(c)["input_features"].contains("observation.image"));
  EXPECT_EQ(to_lerobot_config(c, false)["type"], "avaloha_act");
  EXPECT_EQ(from_lerobot_config(to_lerobot_config(c, false), "x").cameras, c.cameras);
}

TEST(LeRobotPipeline, OursIsLeRobotsDefaultAndTheNormaliserIsFoundWhereverItSits) {
  ActConfig c;
  c.cameras = {"top"};
  const auto pre = lerobot_pipeline(c, true), post = lerobot_pipeline(c, false);
  EXPECT_EQ(pre["name"], "policy_preprocessor");
  std::vector<std::string> names;
  for (const auto& st : pre["steps"])
    names.push_back(st["registry_name"]);
  EXPECT_EQ(names, (std::vector<std::string>{"rename_observations_processor", "to_batch_processor",
                                             "device_processor", "normalizer_processor"}));
  EXPECT_EQ(pre["steps"][3]["config"]["features"]["action"]["shape"], nlohmann::json({21}));
  EXPECT_EQ(pre["steps"][3]["config"]["features"]["observation.images.top"]["type"], "VISUAL");
  const auto n = read_normaliser_step(pre, "normalizer_processor", "pre.json");
  EXPECT_EQ(n.state_file, "policy_preprocessor_step_3_normalizer_processor.safetensors");
  EXPECT_EQ(n.index, 3);
  const auto u = read_normaliser_step(post, "unnormalizer_processor", "post.json");
  EXPECT_EQ(u.state_file, "policy_postprocessor_step_0_unnormalizer_processor.safetensors");
  // One more step before it: the file named in the JSON is the one used.
  auto longer = pre;
  longer["steps"].insert(longer["steps"].begin() + 3,
                         nlohmann::json::object({{"registry_name", "audio_processor"}}));
  longer["steps"][4]["state_file"] = "policy_preprocessor_step_4_normalizer_processor.safetensors";
  longer["steps"][4]["config"]["eps"] = 1e-6;
  const auto l = read_normaliser_step(longer, "normalizer_processor", "pre.json");
  EXPECT_EQ(l.state_file, "policy_preprocessor_step_4_normalizer_processor.safetensors");
  EXPECT_EQ(l.index, 4);
  EXPECT_DOUBLE_EQ(l.eps, 1e-6);
}

TEST(LeRobotPipeline, WhatAvalohaWouldNotApplyAsLeRobotDoesIsNamed) {
  ActConfig c;
  c.cameras = {"top"};
  const auto pre = lerobot_pipeline(c, true);
  auto refused = [](const nlohmann::json& j, const char* step) {
    try {
      read_normaliser_step(j, step, "policy_preprocessor.json");
    } catch (const std::runtime_error& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  auto j = pre;
  j["steps"][0]["config"]["rename_map"] = {{"observation.images.cam", "observation.images.top"}};
  EXPECT_NE(refused(j, "normalizer_processor").find("renames observations"), std::string::npos);
  j = pre;
  j["steps"][1] = {{"class", "my_pkg.MyStep"}, {"config", nlohmann::json::object()}};
  EXPECT_NE(refused(j, "normalizer_processor").find("step 1 is a custom class (my_pkg.MyStep)"),
            std::string::npos);
  j = pre;
  j["steps"][1]["registry_name"] = "delta_action_processor";
  EXPECT_NE(refused(j, "normalizer_processor").find("step 1 is delta_action_processor"),
            std::string::npos);
  EXPECT_NE(refused(pre, "unnormalizer_processor").find("swapped"), std::string::npos);
  j = pre;
  j["steps"][3]["state_file"] = "../elsewhere.safetensors";
  EXPECT_NE(refused(j, "normalizer_processor").find("must be a file name"), std::string::npos);
  j = pre;
  j["steps"][3]["config"]["norm_map"]["STATE"] = "MIN_MAX";
  EXPECT_NE(refused(j, "normalizer_processor").find("norm_map.STATE is \"MIN_MAX\""),
            std::string::npos);
  j = pre;
  j["steps"][3].erase("state_file");
  EXPECT_NE(refused(j, "normalizer_processor").find("has no \"state_file\""), std::string::npos);
  j = pre;
  j["steps"].erase(3);
  EXPECT_NE(refused(j, "normalizer_processor").find("no normalizer_processor step"),
            std::string::npos);
  EXPECT_NE(refused(nlohmann::json::array(), "normalizer_processor").find("no \"steps\" list"),
            std::string::npos);
}

}  // namespace
}  // namespace avaloha::act
