// Bring-up, step 5: slow sweeps of the wrist with torque on, watching current.
#include "bringup_parts.hpp"

namespace avaloha::app::bringup_detail {

std::vector<std::string> Bringup::sweep_joints() const {
  std::vector<std::string> joints;
  if (!o_.sweep_joints.empty()) {
    std::stringstream in(o_.sweep_joints);
    for (std::string j; std::getline(in, j, ',');)
      joints.push_back(j);
  } else {
    for (const auto* s : commanded())
      if (s->joint.rfind("wrist", 0) == 0) joints.push_back(std::string(s->joint));
  }
  for (const auto& j : joints) {
    const auto all = commanded();
    if (std::none_of(all.begin(), all.end(), [&](const auto* s) { return s->joint == j; }))
      throw ConfigError("--sweep-joints: no joint '" + j + "' in the " + std::string(layout_.name) +
                        " layout");
  }
  return joints;
}

void Bringup::hold_all() {
  for (const auto& s : layout_.servos) {
    if (!s.commanded) continue;
    const auto now = present_position(s.id);
    const auto r = write_reg(s.id, p::reg::kGoalPosition, 4, now);
    if (!r.ok()) bus_failure(r, "setting the goal to where it is");
  }
  for (const auto& s : layout_.servos) {
    const auto r = write_reg(s.id, p::reg::kTorqueEnable, 1, 1);
    if (!r.ok()) bus_failure(r, "turning torque on");
  }
}

void Bringup::sweep() {
  const auto joints = sweep_joints();
  for (const auto& s : layout_.servos) {
    const auto hw = read_value(s.id, p::reg::kHardwareErrorStatus, 1, false, "hardware_error");
    if (hw != 0)
      throw StepFailed(label(s.id) + " reports a hardware error: " + hw_error_names(int(hw)) +
                       "; clear it (avaloha dxl reboot) before sweeping");
  }
  std::string list;
  for (const auto& j : joints)
    list += (list.empty() ? "" : ", ") + j;
  say("  torque on (every joint holds where it is), then " + list + " turn slowly at " +
      num(o_.sweep_speed_deg_s) + " deg/s; a current above " + num(o_.spike_ma) +
      " mA stops the sweep there");
  ask("The arm will move. Keep clear of it. Start the sweep?");
  hold_all();
  std::vector<SweepResult> results;
  for (const auto& j : joints)
    results.push_back(sweep_joint(j));
  // Narrow the limits where the sweep met resistance: servo EEPROM and the calibration file.
  std::vector<Change> c;
  for (const auto& r : results) {
    if (r.lo_after != r.lo_before)
      c.push_back(change(r.id, p::reg::kMinPositionLimit, r.lo_before, r.lo_after,
                         "the sweep met resistance"));
    if (r.hi_after != r.hi_before)
      c.push_back(change(r.id, p::reg::kMaxPositionLimit, r.hi_before, r.hi_after,
                         "the sweep met resistance"));
  }
  json out = json::array();
  for (const auto& r : results) {
    const auto plot = (fs::path(o_.out) / ("sweep_" + r.joint + ".png")).string();
    plot_sweep(r, plot);
    json samples = json::array();
    for (const auto& s : r.samples)
      samples.push_back({s.t, s.goal_deg, s.position_deg, s.current_ma, s.temperature_c});
    double peak = 0;
    for (const auto& s : r.samples)
      peak = std::max(peak, std::fabs(s.current_ma));
    out.push_back({{"joint", r.joint},
                   {"id", r.id},
                   {"limits_before", {r.lo_before, r.hi_before}},
                   {"limits_after", {r.lo_after, r.hi_after}},
                   {"peak_current_ma", peak},
                   {"events", r.events},
                   {"plot", plot},
                   {"samples_columns", {"t_s", "goal_deg", "position_deg", "current_ma", "temp_c"}},
                   {"samples", samples}});
  }
  state_["steps"]["sweep"]["joints"] = out;
  save_state();
  if (!c.empty()) {
    // EEPROM needs torque off on the servo: that one joint goes limp for the write.
    apply(c, "Narrow these limits (that joint goes limp for the write, then holds again)?");
    for (const auto& r : results) {
      auto& jc = joint_cal(r.joint);
      const auto* slot = p::find_slot(layout_, r.id);
      jc.min_position = r.lo_after != slot->min_position ? std::optional(r.lo_after) : std::nullopt;
      jc.max_position = r.hi_after != slot->max_position ? std::optional(r.hi_after) : std::nullopt;
    }
    save_calibration();
    hold_all();
  }
  say("  the arm holds its pose with torque on (the zero step turns it off)");
}

// One joint swept by host::SweepController in host::Loop over that servo (SweepServoArm), on
// the monotonic clock at --sweep-rate-hz; the limits narrow where it met resistance.
Bringup::SweepResult Bringup::sweep_joint(const std::string& joint) {
  const p::ServoSlot* slot = nullptr;
  for (const auto* s : commanded())
    if (s->joint == joint) slot = s;
  SweepResult r{joint, slot->id, {}, 0, 0, 0, 0, {}};
  r.lo_before = r.lo_after = static_cast<std::int32_t>(
      read_value(slot->id, p::reg::kMinPositionLimit, 4, false, "min_position_limit"));
  r.hi_before = r.hi_after = static_cast<std::int32_t>(
      read_value(slot->id, p::reg::kMaxPositionLimit, 4, false, "max_position_limit"));
  const double ticks_per_deg = 4096.0 / 360.0;
  const auto margin = static_cast<std::int32_t>(std::lround(o_.margin_deg * ticks_per_deg));
  const std::int32_t zero = state_.contains("zero_ticks")
                                ? state_["zero_ticks"].value(joint, p::kCenterTick)
                                : p::kCenterTick;
  const auto range = static_cast<std::int32_t>(std::lround(o_.sweep_range_deg * ticks_per_deg));
  const std::int32_t lo = std::max(r.lo_before + 2, zero - range);
  const std::int32_t hi = std::min(r.hi_before - 2, zero + range);
  say("  " + label(slot->id) + ": sweep " + std::to_string(lo) + " .. " + std::to_string(hi) +
      " ticks from " + std::to_string(present_position(slot->id)));
  host::SweepParams sp;
  sp.lower = p::position_to_rad(lo);
  sp.upper = p::position_to_rad(hi);
  sp.step = o_.sweep_speed_deg_s * p::kPi / 180.0 / o_.sweep_rate_hz;
  sp.spike = o_.spike_ma;
  sp.back_off = 2 * margin * p::kRadPerTick;
  sp.reach = 8 * p::kRadPerTick;
  sp.settle_ticks = static_cast<int>(o_.sweep_rate_hz / 4);
  sp.stall_ticks = static_cast<int>(2 * o_.sweep_rate_hz);  // 2 s short of the goal: blocked
  host::SweepController sweep(sp);
  // Down, up and back over the range, each with a settle or a stall: a bound, not a schedule.
  const auto ticks = static_cast<std::int64_t>(3 * (sp.upper - sp.lower) / sp.step) +
                     3 * (sp.settle_ticks + sp.stall_ticks) + 100;
  hal::MonotonicClock clock;
  std::atomic<bool> stop{false};
  SweepServoArm arm(bus(), slot->id, r.lo_before, r.hi_before, o_.max_temperature_c, clock, op_,
                    stop, static_cast<std::size_t>(ticks));
  hal::Arm* arms[] = {&arm};
  host::LoopConfig lc;
  lc.period_ns = static_cast<std::int64_t>(1e9 / o_.sweep_rate_hz);
  lc.max_ticks = ticks;
  lc.max_step = 2 * sp.step;
  host::Loop loop(lc, arms, {}, clock, sweep);
  const auto stopped = loop.run(&stop);
  r.samples = arm.take_samples();
  switch (stopped) {
    case host::StopReason::kControllerFinished:
      break;
    case host::StopReason::kStopRequested:
      throw StepFailed("stopped by Ctrl-C during the sweep: " + label(slot->id) +
                       " holds where it was, torque on; every write completed");
    case host::StopReason::kArmFault:
      sweep_failure(arm, slot->id);
    default:
      throw StepFailed(label(slot->id) + ": the sweep did not finish (" +
                       host::stop_reason_name(stopped) + "): " + loop.why());
  }
  for (const bool down : {true, false}) {
    const auto stop_at = down ? sweep.low_stop() : sweep.high_stop();
    if (!stop_at) continue;
    const auto at = p::rad_to_position(*stop_at);
    auto& limit = down ? r.lo_after : r.hi_after;
    limit = down ? std::min(r.hi_before - 1, at + margin) : std::max(r.lo_after + 1, at - margin);
    r.events.push_back("current above " + num(o_.spike_ma) + " mA at " + std::to_string(at) +
                       " ticks going " + (down ? "down: min" : "up: max") + " limit -> " +
                       std::to_string(limit));
    say("  " + r.events.back());
  }
  if (r.events.empty()) say("  " + joint + ": no resistance over the range");
  return r;
}

void Bringup::plot_sweep(const SweepResult& r, const std::string& path) const {
  const int w = 720, h = 400, left = 70, right = 20, top = 30, bottom = 50;
  cv::Mat img(h, w, CV_8UC3, cv::Scalar(255, 255, 255));
  if (r.samples.empty()) return;
  double x0 = 1e9, x1 = -1e9, y1 = o_.spike_ma * 1.2;
  for (const auto& s : r.samples) {
    x0 = std::min(x0, s.position_deg);
    x1 = std::max(x1, s.position_deg);
    y1 = std::max(y1, std::fabs(s.current_ma) * 1.1);
  }
  if (x1 - x0 < 1) x1 = x0 + 1;
  auto px = [&](double x) {
    return left + static_cast<int>((x - x0) / (x1 - x0) * (w - left - right));
  };
  auto py = [&](double y) {
    return top + static_cast<int>((y1 - y) / (2 * y1) * (h - top - bottom));
  };
  cv::rectangle(img, {left, top}, {w - right, h - bottom}, cv::Scalar(0, 0, 0), 1);
  cv::line(img, {left, py(0)}, {w - right, py(0)}, cv::Scalar(200, 200, 200), 1);
  for (const double lim : {o_.spike_ma, -o_.spike_ma})
    cv::line(img, {left, py(lim)}, {w - right, py(lim)}, cv::Scalar(0, 0, 220), 1, cv::LINE_AA);
  for (std::size_t i = 1; i < r.samples.size(); ++i) {
    const auto& a = r.samples[i - 1];
    const auto& b = r.samples[i];
    cv::line(img, {px(a.position_deg), py(a.current_ma)}, {px(b.position_deg), py(b.current_ma)},
             cv::Scalar(180, 90, 0), 1, cv::LINE_AA);
  }
  auto limit_line = [&](std::int32_t ticks, bool narrowed) {
    const double deg = p::position_to_rad(ticks) * 180 / p::kPi;
    if (deg < x0 || deg > x1) return;
    cv::line(img, {px(deg), top}, {px(deg), h - bottom},
             narrowed ? cv::Scalar(0, 150, 0) : cv::Scalar(150, 150, 150), 2);
  };
  limit_line(r.lo_after, r.lo_after != r.lo_before);
  limit_line(r.hi_after, r.hi_after != r.hi_before);
  char text[160];
  std::snprintf(text, sizeof text,
                "%s (ID %d): current vs position; red: spike threshold, green: new limit",
                r.joint.c_str(), r.id);
  cv::putText(img, text, {left, 20}, cv::FONT_HERSHEY_SIMPLEX, 0.45, cv::Scalar(0, 0, 0), 1,
              cv::LINE_AA);
  std::snprintf(text, sizeof text, "%.0f deg", x0);
  cv::putText(img, text, {left, h - bottom + 18}, cv::FONT_HERSHEY_SIMPLEX, 0.4,
              cv::Scalar(0, 0, 0), 1);
  std::snprintf(text, sizeof text, "%.0f deg", x1);
  cv::putText(img, text, {w - right - 60, h - bottom + 18}, cv::FONT_HERSHEY_SIMPLEX, 0.4,
              cv::Scalar(0, 0, 0), 1);
  cv::putText(img, "position (servo frame)", {w / 2 - 70, h - 15}, cv::FONT_HERSHEY_SIMPLEX, 0.45,
              cv::Scalar(0, 0, 0), 1);
  std::snprintf(text, sizeof text, "+%.0f mA", y1);
  cv::putText(img, text, {5, top + 12}, cv::FONT_HERSHEY_SIMPLEX, 0.4, cv::Scalar(0, 0, 0), 1);
  std::snprintf(text, sizeof text, "-%.0f mA", y1);
  cv::putText(img, text, {5, h - bottom}, cv::FONT_HERSHEY_SIMPLEX, 0.4, cv::Scalar(0, 0, 0), 1);
  cv::imwrite(path, img);
}

}  // namespace avaloha::app::bringup_detail
