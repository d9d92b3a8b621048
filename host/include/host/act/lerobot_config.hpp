// LeRobot's ACT config.json (draccus' encoding) to and from our ActConfig; torch-free.
#pragma once

#include <nlohmann/json.hpp>
#include <string>

#include "host/act/policy.hpp"

namespace avaloha::act {

nlohmann::json to_lerobot_config(const ActConfig& c);
// Throws std::runtime_error naming `where` and the field for anything LeRobot would not load.
ActConfig from_lerobot_config(const nlohmann::json& j, const std::string& where);

}  // namespace avaloha::act
