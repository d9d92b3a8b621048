// Bring-up, steps 3 and 4: zero with torque off at the reference pose, and which way each joint
// turns.
#include "bringup_parts.hpp"

namespace avaloha::app::bringup_detail {

void Bringup::zero() {
  torque_off_all("zeroing is done by hand");
  wait_for_operator(
      "Hold the arm at the reference pose: every joint at 0 (arm stretched forward, level, the "
      "camera looking straight ahead).");
  json zeros = json::object();
  const double max_rad = o_.max_offset_deg * p::kPi / 180.0;
  std::vector<std::pair<std::string, double>> offsets;
  for (const auto* s : commanded()) {
    const auto ticks = present_position(s->id);
    const double angle = p::position_to_rad(ticks);
    if (std::fabs(angle) > max_rad)
      throw StepFailed(std::string(s->joint) + " reads " + num(angle * 180 / p::kPi, 1) +
                       " deg from its zero, more than --max-offset-deg " + num(o_.max_offset_deg) +
                       ": is the arm at the reference pose? (nothing was written)");
    const auto& jc = joint_cal(s->joint);
    offsets.emplace_back(std::string(s->joint), -jc.direction * angle);
    zeros[std::string(s->joint)] = ticks;
  }
  for (const auto& [name, off] : offsets) {
    char line[160];
    std::snprintf(line, sizeof line, "  %s: offset %+.4f -> %+.4f rad", name.c_str(),
                  joint_cal(name).offset, off);
    say(line);
  }
  ask("Write these offsets to " + calibration_path().string() + "?");
  for (const auto& [name, off] : offsets)
    joint_cal(name).offset = off;
  save_calibration();
  state_["zero_ticks"] = zeros;
}

void Bringup::directions() {
  if (!state_.contains("zero_ticks"))
    throw StepFailed("run the zero step first: directions are measured from the zero pose");
  torque_off_all("directions are checked by hand");
  const double threshold = o_.hand_threshold_deg * p::kPi / 180.0;
  json result = json::object();
  std::vector<std::pair<std::string, int>> found;
  for (const auto* s : commanded()) {
    const std::string joint(s->joint);
    const auto zero_ticks = state_["zero_ticks"].value(joint, p::kCenterTick);
    if (interactive_)
      op_.say("  move " + joint + " by hand: " + positive_hint(joint) + ", at least " +
              num(o_.hand_threshold_deg) + " deg ...");
    const auto until =
        SteadyClock::now() + std::chrono::milliseconds(static_cast<long>(o_.hand_timeout_s * 1000));
    double moved = 0.0;
    for (;;) {
      check_stop();
      moved = p::position_to_rad(present_position(s->id)) - p::position_to_rad(zero_ticks);
      if (std::fabs(moved) >= threshold || SteadyClock::now() >= until) break;
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    if (std::fabs(moved) < threshold) {
      say("  " + joint + ": not moved, direction not checked");
      result[joint] = {{"checked", false}};
      continue;
    }
    const int dir = moved > 0 ? 1 : -1;
    result[joint] = {{"checked", true}, {"moved_rad", moved}, {"direction", dir}};
    found.emplace_back(joint, dir);
    say("  " + joint + ": moved " + num(moved, 3) + " rad, direction " + std::to_string(dir) +
        (dir != joint_cal(joint).direction ? " (changes)" : ""));
  }
  state_["steps"]["directions"]["joints"] = result;
  ask("Write these directions (and the offsets that follow from them) to " +
      calibration_path().string() + "?");
  for (const auto& [joint, dir] : found) {
    auto& jc = joint_cal(joint);
    const double zero_angle = p::position_to_rad(state_["zero_ticks"].value(joint, p::kCenterTick));
    jc.direction = dir;
    jc.offset = -dir * zero_angle;
  }
  save_calibration();
}

}  // namespace avaloha::app::bringup_detail
