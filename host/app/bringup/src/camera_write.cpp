// Bring-up, steps 6 and 7: the ZED Mini's side-by-side stream; the calibration file and the report.
#include "bringup_parts.hpp"
#include "protocol/robot_description.hpp"

namespace avaloha::app::bringup_detail {

void Bringup::camera() {
  if (o_.camera.empty() || o_.camera == "none") {
    say("  no --camera given: skipped (give /dev/videoN of the ZED Mini)");
    state_["steps"]["camera"]["skipped"] = true;
    return;
  }
  const bool device = o_.camera.rfind("/dev/", 0) == 0;
  cv::VideoCapture cap;
  if (device) {
    cap.open(o_.camera, cv::CAP_V4L2);
    cap.set(cv::CAP_PROP_FOURCC, cv::VideoWriter::fourcc('M', 'J', 'P', 'G'));
    cap.set(cv::CAP_PROP_FRAME_WIDTH, 2560);
    cap.set(cv::CAP_PROP_FRAME_HEIGHT, 720);
    cap.set(cv::CAP_PROP_FPS, 30);
  } else {
    cap.open(o_.camera);
  }
  if (!cap.isOpened())
    throw StepFailed("cannot open the camera " + o_.camera +
                     ": is the ZED Mini plugged into a USB 3 port? (v4l2-ctl --list-devices)");
  cv::Mat frame, last;
  int frames = 0;
  const auto t0 = SteadyClock::now();
  const auto until = t0 + std::chrono::milliseconds(static_cast<long>(o_.camera_seconds * 1000));
  while (SteadyClock::now() < until && cap.read(frame) && !frame.empty()) {
    ++frames;
    frame.copyTo(last);
    check_stop();
  }
  const double seconds = std::chrono::duration<double>(SteadyClock::now() - t0).count();
  if (frames == 0 || last.empty())
    throw StepFailed(o_.camera + " opened but gave no frame in " + num(o_.camera_seconds, 1) +
                     " s");
  const double fps = device ? frames / seconds : cap.get(cv::CAP_PROP_FPS);
  const int width = last.cols, height = last.rows;
  json j = {{"device", o_.camera}, {"width", width},
            {"height", height},    {"frames", frames},
            {"fps", fps},          {"fps_source", device ? "measured" : "file's nominal rate"}};
  // ZED modes, side by side: HD2K 4416x1242, HD1080 3840x1080, HD720 2560x720, VGA 1344x376.
  const std::pair<int, int> modes[] = {{4416, 1242}, {3840, 1080}, {2560, 720}, {1344, 376}};
  const bool known = std::any_of(std::begin(modes), std::end(modes), [&](const auto& m) {
    return m.first == width && m.second == height;
  });
  if (!known) {
    throw StepFailed(o_.camera + " delivers " + std::to_string(width) + "x" +
                     std::to_string(height) +
                     ", not a ZED side-by-side mode (2560x720, 1344x376, 3840x1080, 4416x1242): "
                     "a single camera, or the ZED opened at another size");
  }
  const cv::Mat l = last(cv::Rect(0, 0, width / 2, height));
  const cv::Mat rgt = last(cv::Rect(width / 2, 0, width / 2, height));
  cv::Mat diff;
  cv::absdiff(l, rgt, diff);
  const double mean_diff = cv::mean(diff)[0];
  j["left_right_mean_abs_diff"] = mean_diff;
  const auto png = (fs::path(o_.out) / "camera.png").string();
  cv::imwrite(png, last);
  j["frame"] = png;
  state_["steps"]["camera"] = j;
  if (mean_diff < 0.5)
    throw StepFailed("the two halves of " + o_.camera +
                     " are identical: not a stereo pair (a duplicated mono stream?)");
  if (fps < 10)
    throw StepFailed(o_.camera + " gives " + num(fps, 1) +
                     " frames/s; the loop needs 25-30 (USB 2 port? another program using it?)");
  say("  " + std::to_string(width) + "x" + std::to_string(height) + " side by side (two " +
      std::to_string(width / 2) + "x" + std::to_string(height) + " eyes), " + num(fps, 1) +
      " frames/s, halves differ by " + num(mean_diff, 1) + " grey levels; frame in " + png);
}

void Bringup::write_outputs() {
  save_calibration();
  // Load it the way `avaloha run` will: a file the loop refuses is a failure here.
  const auto cal = hal::load_calibration(calibration_path().string());
  hal::JointMap map(cal);
  json joints = json::array();
  std::ofstream md(fs::path(o_.out) / "report.md");
  md << "# Bring-up of the " << layout_.name << " arm on " << o_.bus.port << "\n\n"
     << "| joint | ID | offset rad | direction | limits (ticks) |\n|---|---|---|---|---|\n";
  for (int j = 0; j < map.size(); ++j) {
    double offset = 0;
    int dir = 1;
    for (const auto& [name, jc] : cal.joints)
      if (name == map.joint_name(j)) offset = jc.offset, dir = jc.direction;
    md << "| " << map.joint_name(j) << " | " << int{map.id(j)} << " | " << offset << " | " << dir
       << " | " << map.min_ticks(j) << " .. " << map.max_ticks(j) << " |\n";
    joints.push_back({{"joint", std::string(map.joint_name(j))},
                      {"id", map.id(j)},
                      {"offset", offset},
                      {"direction", dir},
                      {"min_ticks", map.min_ticks(j)},
                      {"max_ticks", map.max_ticks(j)}});
  }
  md << "\nWritten to the servos:\n\n";
  for (const auto& w : state_["written"])
    md << "- " << w["step"].get<std::string>() << ": ID " << w["id"] << " "
       << w["register"].get<std::string>() << " " << w["from"].dump() << " -> " << w["to"].dump()
       << "\n";
  if (state_["steps"].contains("sweep") && state_["steps"]["sweep"].contains("joints")) {
    md << "\n## Sweeps\n\n";
    for (const auto& s : state_["steps"]["sweep"]["joints"]) {
      md << "- " << s["joint"].get<std::string>() << ": peak " << s["peak_current_ma"].get<double>()
         << " mA";
      for (const auto& e : s["events"])
        md << "; " << e.get<std::string>();
      md << " ![" << s["joint"].get<std::string>() << "]("
         << fs::path(s["plot"].get<std::string>()).filename().string() << ")\n";
    }
  }
  if (state_["steps"].contains("camera") && state_["steps"]["camera"].contains("width")) {
    const auto& c = state_["steps"]["camera"];
    md << "\n## Camera\n\n"
       << c["width"] << "x" << c["height"] << " at " << c["fps"] << " frames/s ("
       << c["fps_source"].get<std::string>() << "), ![frame](camera.png)\n";
  }
  state_["calibration"] = {{"path", calibration_path().string()}, {"joints", joints}};
  // The arm the calibration was made for (its port's udev link), else the AV arm this procedure
  // is first for.
  const auto* arm = p::find_arm(calibration_.arm);
  const std::string arm_name(arm ? arm->name : p::active_vision_arm().name);
  say("  calibration: " + calibration_path().string() +
      " (in a run config: \"arms\": [{\"name\": \"" + arm_name + "\", \"port\": \"" + o_.bus.port +
      "\", \"calibration\": \"" + calibration_path().string() + "\"}])");
  say("  report: " + (fs::path(o_.out) / "report.md").string());
}

}  // namespace avaloha::app::bringup_detail
