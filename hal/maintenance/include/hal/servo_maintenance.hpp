// Servo maintenance on one Dynamixel bus, the one library bring-up, `avaloha dxl` and the bus demo
// call: scans, registers by name with strict values and range / EEPROM checks, ID / baud /
// return-delay moves that check before and verify after, a replacement moved into its place,
// reboot-and-wait. Nothing here prints or names a front end's commands: results and typed errors,
// which the front end turns into its words and exit codes.
#pragma once

#include <chrono>
#include <cstdint>
#include <functional>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "hal/dxl_bus.hpp"
#include "hal/expected.hpp"
#include "protocol/arm_layout.hpp"
#include "protocol/control_table.hpp"

namespace avaloha::hal::maintenance {

// What went wrong, as a kind a front end acts on, with a message naming the servo, register or
// value.
struct MaintenanceError {
  enum class Kind : std::uint8_t {
    kBadValue,         // a value that is not one (a typo, a unit, out of its form)
    kUnknownRegister,  // the model has no register of that name
    kUnknownAddress,   // ... or at that address
    kReadOnly,         // the register cannot be written
    kOutOfRange,       // the value is outside the register's range
    kCheckedMove,      // the ID or baud rate: only their checked moves change them
    kSafetyRegister,   // a register the arm's calibration and limits rely on
    kTorqueOn,         // an EEPROM write while the servo holds torque
    kIdTaken,          // the new ID answers already
    kNoAnswer,         // the servo does not answer (where it should, after a move)
    kBus,              // the link or the servo's status reported a failure
    kAdapterLost,      // the port went away
    kStopped,          // the caller asked to stop between two steps
  };
  Kind kind = Kind::kBus;
  std::string message;
  std::uint8_t id = 0;     // the servo concerned
  std::string subject;     // the register concerned (canonical name), where one is
  std::string detail;      // kSafetyRegister: what the register is for
  std::int64_t value = 0;  // the value asked for, where one was
  // The request was wrong (fix the input), rather than the bus or a servo.
  bool bad_input() const noexcept;
};
template <class T>
using Result = Expected<T, MaintenanceError>;
struct Done {};

struct FoundServo {
  std::uint8_t id = 0;
  std::uint32_t baud = 0;
  std::uint16_t model = 0;
  std::uint8_t firmware = 0;
  std::string joint;  // its joint in the given layout (or the first layout that fits)
  int drive_mode = -1, operating_mode = -1, secondary_id = -1, return_delay = -1;
  int torque = -1, hardware_error = -1;  // -1: could not be read
};
struct LayoutMatch {
  std::string layout, description;
  std::uint32_t baud = 0;
};
// Something a scan noticed that a person should fix.
struct ScanWarning {
  enum class Kind : std::uint8_t {
    kFactorySettings,  // ID 1 at 57600 bps: a replacement servo as it came (give it ID and baud)
    kReturnDelay,      // a Return Delay Time above 0 (each sync read pays it per servo)
    kHardwareError,    // its hardware error status is set (a reboot clears it)
    kBaudRefused,      // the port could not take a baud rate
  };
  Kind kind;
  std::uint8_t id = 0;
  std::string message;
};
struct ScanReport {
  std::vector<FoundServo> servos;
  std::vector<LayoutMatch> layouts;  // layouts whose every servo answered (and nothing else)
  std::vector<ScanWarning> warnings;
};

struct ScanOptions {
  const protocol::ArmLayout* label = nullptr;       // name joints after this layout (nullptr: the
                                                    // first layout the servo's ID and model fit)
  std::function<void(std::uint32_t baud)> at_baud;  // told as each baud rate starts
  std::function<bool()> stop;                       // true: stop between two pings (kStopped)
  int attempts = 1;  // tries of each register read after a ping (a lost or garbled reply)
};
// Pings every id at every baud (the bus ends at the last baud tried).
Result<ScanReport> scan(DxlBus& bus, std::span<const std::uint8_t> ids,
                        std::span<const std::uint32_t> bauds, const ScanOptions& options = {});

std::string model_name(std::uint16_t model_number);
// The control table of `id`'s model; a silent servo or an unknown model is a kBus error.
Result<const protocol::ModelInfo*> probe_model(DxlBus& bus, std::uint8_t id);

std::int64_t decode(const protocol::RegisterInfo& reg, std::span<const std::uint8_t> bytes);
// "0.1234 rad" (empty for registers without a unit).
std::string format_si(const protocol::RegisterInfo& reg, std::int64_t raw);

// A value as the user typed it. Raw: a whole decimal or 0x number and nothing else ("1e3",
// "1.9", "2048abc" are refused: on a robot each is a full swing). SI (`si`): a finite number in
// the register's unit, rounded to the nearest raw step.
Result<std::int64_t> parse_value(const protocol::RegisterInfo& reg, const std::string& text,
                                 bool si);

struct RegisterValue {
  std::string name;
  const protocol::RegisterInfo* info = nullptr;
  std::int64_t raw = 0;
};
Result<std::vector<RegisterValue>> read_registers(DxlBus& bus, const protocol::ModelInfo& model,
                                                  std::uint8_t id,
                                                  std::span<const std::string> names);
// Every single-value register of the EEPROM and the RAM people look at (addresses 0..147).
Result<std::vector<RegisterValue>> dump(DxlBus& bus, const protocol::ModelInfo& model,
                                        std::uint8_t id);

struct WriteReport {
  std::optional<std::int64_t> old;  // what it held before (if it could be read)
  std::int64_t value = 0;
};
// A register as the user named it, resolved to the model's own: any spelling find_register
// takes ("ID", "Baud_Rate", "baud-rate"), or its address (decimal or 0x). Every check after
// this judges the canonical register, never the text.
Result<protocol::RegisterRef> resolve_register(const protocol::ModelInfo& model,
                                               std::string_view name_or_address);
// Why a register is kept from plain writes: the EEPROM registers the arm's calibration, joint
// map and safety envelope rely on (ID, baud rate, drive and operating mode, secondary ID,
// protocol, homing offset, the limits). nullptr for the others.
const char* safety_register_role(const protocol::RegisterInfo& reg) noexcept;
struct WriteOptions {
  // Lets write_register change a safety register other than the ID and the baud rate (which
  // set_id / set_baud always check): the caller takes over what the stack's checks guarantee.
  bool override_safety = false;
};
// Writes one register (resolve_register's forms): refuses read-only registers, values out of
// range and EEPROM writes with torque on. The ID and the baud rate are refused here: set_id and
// set_baud check and verify those moves (a bare write can leave two servos on one ID, or one
// nobody can reach); the other safety registers need `override_safety`.
Result<WriteReport> write_register(DxlBus& bus, const protocol::ModelInfo& model, std::uint8_t id,
                                   const std::string& name, std::int64_t value,
                                   WriteOptions options = {});

// Gives `id` the ID `new_id` after checking nobody answers there; verifies it answers after.
Result<WriteReport> set_id(DxlBus& bus, std::uint8_t id, int new_id);
// Moves `id` to `new_baud`; the bus follows and checks the servo answers there.
Result<WriteReport> set_baud(DxlBus& bus, std::uint8_t id, std::uint32_t new_baud);
// Return Delay Time in microseconds (even, 0..508).
Result<WriteReport> set_return_delay(DxlBus& bus, std::uint8_t id, int us);

// A servo found at `from` (a replacement at factory settings, a servo at the wrong ID) moved to
// its place: at its own baud, torque off and the Return Delay Time (each read back), the ID
// (refused when the new one answers already; verified after), then the baud rate; the bus ends
// at the new baud, where the servo must answer as `model`. `stop` is asked between the writes.
struct ServoAddress {
  std::uint8_t id = 0;
  std::uint32_t baud = 0;
};
Result<Done> move_servo(DxlBus& bus, ServoAddress from, ServoAddress to, std::uint16_t model,
                        int return_delay_register, const std::function<bool()>& stop = {});

// Reboots `id` (clearing a hardware-error shutdown; torque comes back off) and waits until it
// answers again, at most `timeout`; how long it took.
Result<std::chrono::nanoseconds> reboot_and_wait(
    DxlBus& bus, std::uint8_t id,
    std::chrono::milliseconds timeout = std::chrono::milliseconds(3000));

// One sample of a servo's live state (dxl monitor).
struct ServoSample {
  std::uint8_t id = 0;
  LinkStatus link = LinkStatus::kNotAttempted;
  std::int32_t position = 0, current = 0, velocity = 0, temperature = 0;  // raw
  std::uint8_t error = 0;   // the status packet's error byte
  int hardware_error = -1;  // -1: not read
};
// Positions, currents, velocities and temperatures of several servos in one sync read per
// sample (126..146), and their hardware error status in another.
class Monitor {
 public:
  Monitor(std::vector<std::uint8_t> ids, bool fast);
  // Reads every servo once; the samples stay valid until the next call.
  std::span<const ServoSample> sample(DxlBus& bus);
  std::chrono::nanoseconds last_round_trip() const noexcept { return round_trip_; }

 private:
  ReadGroup state_, errors_;
  std::vector<ServoSample> samples_;
  std::chrono::nanoseconds round_trip_{0};
};

}  // namespace avaloha::hal::maintenance
