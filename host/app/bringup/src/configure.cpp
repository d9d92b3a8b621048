// Bring-up, step 2: modes, limits, the pan servo's new role, the shadows.
#include "bringup_parts.hpp"

namespace avaloha::app::bringup_detail {

void Bringup::configure() {
  const auto target_baud = *p::baud_from_register(layout_.baud_register);
  at_baud(target_baud);
  // Everything is read and checked before anything is written.
  for (const auto& s : layout_.servos) {
    const auto ping = bus().ping(s.id);
    if (ping.link != hal::LinkStatus::kOk) {
      hal::ServoReply r;
      r.id = s.id;
      r.link = ping.link;
      bus_failure(r, "pinging (run the discover step first)");
    }
    const auto hw = read_value(s.id, p::reg::kHardwareErrorStatus, 1, false, "hardware_error");
    if (hw != 0)
      throw StepFailed(label(s.id) + " reports a hardware error: " + hw_error_names(int(hw)) +
                       ". Find the cause (a blocked joint, the supply), then clear it with "
                       "avaloha dxl reboot --port " +
                       o_.bus.port + " --id " + std::to_string(s.id) + ". Nothing was written");
  }
  std::vector<Change> c;
  const bool av = layout_.name == "av7";
  for (const auto& s : layout_.servos) {
    const auto& m = model_of(s.id);
    auto want = [&](std::uint16_t address, std::int64_t value, const std::string& why) {
      const auto ref = p::register_at(m, address);
      const auto now = read_value(s.id, address, ref->info->size, ref->info->is_signed,
                                  std::string(ref->info->name));
      if (now != value) c.push_back(change(s.id, address, now, value, why));
    };
    const bool pan = av && s.joint == "wrist_3";
    want(p::reg::kReturnDelayTime, layout_.return_delay, "no reply delay");
    want(p::reg::kOperatingMode, 3,
         pan ? "position mode: the pan joint, no longer a gripper" : "position mode");
    want(p::reg::kDriveMode, s.drive_mode,
         pan ? "normal direction, velocity-based profile" : "direction of the layout");
    want(p::reg::kSecondaryId, s.secondary_id,
         s.secondary_id == 255 ? "not a shadow" : "shadow of ID " + std::to_string(s.secondary_id));
    want(p::reg::kVelocityLimit, layout_.velocity_limit, "");
    std::int32_t lo = s.min_position, hi = s.max_position;
    for (const auto& [name, jc] : calibration_.joints) {
      if (name != s.joint) continue;
      lo = jc.min_position.value_or(lo);
      hi = jc.max_position.value_or(hi);
    }
    want(p::reg::kMinPositionLimit, lo, lo != s.min_position ? "narrowed by the sweep" : "");
    want(p::reg::kMaxPositionLimit, hi, hi != s.max_position ? "narrowed by the sweep" : "");
    if (pan && m.has_current_sensing) {
      const auto ref = p::register_at(m, p::reg::kCurrentLimit);
      want(p::reg::kCurrentLimit, ref->info->default_value,
           "the factory limit; a gripper's low limit would stall the pan");
    }
  }
  apply(c, "Write these " + std::to_string(c.size()) + " changes?");
  state_["steps"]["configure"]["changes"] = c.size();
  check_shadows();
}

void Bringup::check_shadows() {
  json shadows = json::array();
  for (const auto& s : layout_.servos) {
    if (s.secondary_id == 255) continue;
    const auto shadow = present_position(s.id);
    const auto master = present_position(s.secondary_id);
    const auto offset = read_value(s.id, p::reg::kHomingOffset, 4, true, "homing_offset");
    const auto gap = master - shadow;
    shadows.push_back({{"shadow", s.id},
                       {"master", s.secondary_id},
                       {"gap_ticks", gap},
                       {"homing_offset", offset}});
    say("  " + label(s.id) + " sits " + std::to_string(gap) + " ticks from its master " +
        label(s.secondary_id));
    if (std::abs(gap) <= o_.shadow_tolerance_ticks) continue;
    // Present Position = actual + Homing Offset in either direction (facts 2.7).
    const auto fixed = offset + gap;
    if (std::abs(fixed) > 1024)
      throw StepFailed(label(s.id) + " is " + std::to_string(gap) +
                       " ticks from its master: more than a Homing Offset can take up (1024). "
                       "Re-seat the horn of one of the pair");
    apply({change(s.id, p::reg::kHomingOffset, offset, fixed,
                  "aligns the shadow with its master; otherwise the pair fight")},
          "Align the shadow?");
  }
  state_["steps"]["configure"]["shadows"] = shadows;
}

}  // namespace avaloha::app::bringup_detail
