// LeRobot's ACT config.json (draccus' encoding) and its processor pipelines
// (policy_preprocessor.json / policy_postprocessor.json) to and from our ActConfig; torch-free.
#pragma once

#include <nlohmann/json.hpp>
#include <string>

#include "host/act/act_config.hpp"

namespace avaloha::act {

// "type" is "act", or "avaloha_act" when LeRobot cannot build the model (`lerobot_loadable`).
nlohmann::json to_lerobot_config(const ActConfig& c, bool lerobot_loadable = true);
// Throws std::runtime_error naming `where` and the field for anything LeRobot would not load.
// Accepts "type": "avaloha_act" too (the caller needs avaloha.json then).
ActConfig from_lerobot_config(const nlohmann::json& j, const std::string& where);

// The statistics key of a camera: "observation.images.<name>", or the name itself when it is a
// whole feature key (LeRobot's single-camera "observation.image").
std::string camera_feature_key(const std::string& camera);

// LeRobot's ACT pipelines as make_act_pre_post_processors builds and save_pretrained writes them:
// rename(0) -> to_batch(1) -> device(2) -> normalizer(3); unnormalizer(0) -> device cpu(1).
nlohmann::json lerobot_pipeline(const ActConfig& c, bool preprocessor, double eps = 1e-8);
inline const char* kPreprocessorJson = "policy_preprocessor.json";
inline const char* kPostprocessorJson = "policy_postprocessor.json";
// The state files of LeRobot's default ACT pipelines (pipeline name + step index + registry name).
inline const char* kNormalizerStateFile =
    "policy_preprocessor_step_3_normalizer_processor.safetensors";
inline const char* kUnnormalizerStateFile =
    "policy_postprocessor_step_0_unnormalizer_processor.safetensors";

// What a pipeline file says about the (un)normaliser: its state file, its eps, its position.
struct NormaliserStep {
  std::string state_file;
  double eps = 1e-8;
  int index = 0;
};
// Reads a pipeline JSON for the step `registry_name` ("normalizer_processor" in the
// preprocessor, "unnormalizer_processor" in the postprocessor). Throws std::runtime_error naming
// `where` and the step for what avaloha would not apply as LeRobot does (a custom class, a
// non-empty rename map, another stateful step, a mode other than MEAN_STD, a path as file name).
NormaliserStep read_normaliser_step(const nlohmann::json& pipeline,
                                    const std::string& registry_name, const std::string& where);

}  // namespace avaloha::act
