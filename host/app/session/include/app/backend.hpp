// What a session runs on: the backend a run config names (the only place besides tests that
// builds one: sim::SimRobot, firmware-sim and hal::DxlArm, UVC cameras through a registered
// opener), with its arms, cameras, clock and period.
#pragma once

#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "app/fwsim_process.hpp"
#include "app/run_config.hpp"
#include "hal/robot.hpp"

namespace avaloha::hal {
class DxlArm;
}  // namespace avaloha::hal
namespace avaloha::sim {
class SimRobot;
}

namespace avaloha::app {

// What the loop runs on; owns whichever backend the config chose.
struct Backend {
  BackendKind kind = BackendKind::kSim;
  std::unique_ptr<sim::SimRobot> sim;
  std::optional<FirmwareSimProcess> fwsim;
  std::vector<std::unique_ptr<hal::DxlArm>> dxl_arms;
  std::vector<std::shared_ptr<void>> devices;  // camera devices, kept open for `cameras`
  std::unique_ptr<hal::Clock> own_clock;
  std::vector<hal::Arm*> arms;
  std::vector<hal::Camera*> cameras;
  hal::Clock* clock = nullptr;
  double period_s = 0.04;
  std::string link_dir;  // hil: firmware-sim's links, removed with the backend

  Backend();
  Backend(Backend&&) noexcept;
  Backend& operator=(Backend&&) noexcept;
  ~Backend();
  // The task's stage now, when the backend knows it (-1 otherwise). Not for the tick on hil.
  int stage();
  // "left_waist", ...: the same names on every backend (protocol/robot_description.hpp).
  std::vector<std::string> joint_names() const;
  // The arms an episode records, in loop order: all but the leader arms (last in the loop),
  // whose joints are the action, not an observation.
  std::vector<hal::Arm*> recorded_arms() const;

 private:
  void release() noexcept;
};

// Builds the backend of a config: starts firmware-sim, opens ports and cameras. Throws
// ConfigError naming the key (a bad file, a camera that does not open, firmware-sim missing).
Backend make_backend(const RunConfig& config, const std::string& where);

// Opens a config's camera device and adds its cameras to the backend; registered by the programs
// that link a camera backend (UVC over OpenCV: app/uvc_cameras.hpp), so the others load no video
// library. Throws ConfigError.
using CameraOpener =
    std::function<void(const UvcDeviceConfig&, Backend&, const std::string& where)>;
void register_camera_opener(CameraOpener opener);
bool has_camera_opener();

}  // namespace avaloha::app
