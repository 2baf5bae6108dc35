#pragma once
// A Dynamixel Protocol 2.0 emulator of the nine wx250s servos, for running the real-arm path
// without hardware: control tables (EEPROM/RAM, access rules), a first-order position
// response, Secondary ID shadows, a PWM gripper within its travel, Status Return Level, and
// fault injection (dropped/corrupted replies, hardware errors, reply delay, silence).
//
// Wx250sBusEmulator is pure (packets in, bytes out, time passed in); EmulatorServer serves it
// on a pseudo-terminal or a tty from its own thread.

#include <array>
#include <atomic>
#include <cstdint>
#include <memory>
#include <mutex>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "services/controller/dynamixel/dxl_packet.h"
#include "services/controller/dynamixel/wx250s_servo_map.h"

namespace clasp::dynamixel {

struct EmulatorOptions {
  // Time constant of the first-order position response toward the goal.
  absl::Duration time_constant = absl::Milliseconds(50);
  // Probability that a status packet is not sent / is sent with a wrong CRC.
  double drop_fraction = 0.0;
  double corrupt_fraction = 0.0;
  // Servo that raises a hardware error (overload, with the alert bit, torque off) once
  // hardware_error_after has passed since start; cleared by REBOOT. 0 = none.
  int hardware_error_id = 0;
  absl::Duration hardware_error_after = absl::ZeroDuration();
  // Delay before each reply (on top of Return Delay Time).
  absl::Duration reply_delay = absl::ZeroDuration();
  // The bus goes silent (no replies at all) this long after start.
  absl::Duration silent_after = absl::InfiniteDuration();
  // ...for this long, then it answers again (infinite: for good).
  absl::Duration silent_for = absl::InfiniteDuration();
  // Seed of the fault randomness.
  uint32_t seed = 1;
  // Wiring faults: this servo is absent from the bus (never answers) / reports the other
  // model's number (XM430 ⇄ XL430). 0 = none.
  int missing_id = 0;
  int wrong_model_id = 0;
  // Initial joint angles (rad) of the arm at power-up (the sleep pose by default).
  std::array<double, 6> initial_joint_rad = {0, -1.80, 1.55, 0, 0.8, 0};
  // Return Delay Time (address 9) at power-up, 2 µs units: the factory 250 (500 µs) unless
  // set; each status packet waits its servo's value (EmulatorServer sleeps it).
  uint8_t return_delay_units = 250;
  // USB-serial adapter latency added once per reply burst (an FTDI's latency timer: 16 ms
  // stock, 1 ms with the udev rule). EmulatorServer only.
  absl::Duration adapter_latency = absl::ZeroDuration();
  // > 0: the replies also take their wire time at this baud (10 bits per byte). A pty moves
  // bytes at memory speed otherwise. EmulatorServer only.
  int wire_baud = 0;
  // The shadow servos' horns are bolted this many ticks off their primary's (a real pair never
  // agrees exactly; Interbotix calibrates a Homing Offset on the shadow, as Connect does).
  int shadow_mount_offset_ticks = 0;
  // Current sensing: an object of this width between the fingers stops them at its half width
  // (0 = none); robot joint `blocked_joint` (robot::JointIndex, -1 = none) stops moving once
  // blocked_after has passed (it pushes against an obstacle: its current rises to stall).
  double gripper_object_width_m = 0.0;
  int blocked_joint = -1;
  absl::Duration blocked_after = absl::ZeroDuration();
  // A rebooted servo answers nothing for this long (a real X-series restarts its firmware;
  // the driver waits, PINGing, up to 2 s).
  absl::Duration reboot_time = absl::ZeroDuration();
};

// Counters for tests and logs.
struct EmulatorStats {
  int64_t packets = 0;    // instruction packets decoded
  int64_t replies = 0;    // status packets sent
  int64_t dropped = 0;    // status packets dropped by fault injection
  int64_t corrupted = 0;  // status packets sent with a bad CRC
};

// One emulated servo: its control table and motion state.
struct EmulatedServo {
  uint8_t primary_id = 0;  // its ID at power-up (the table's ID field may be changed)
  uint16_t model_number = 0;
  std::array<uint8_t, ct::kTableSize> table{};
  double position_tick = 2048;  // logical (after drive-mode direction), fractional
  double velocity_tick_s = 0;
  bool hardware_error_raised = false;
  absl::Time restarting_until = absl::InfinitePast();  // after a REBOOT: deaf until then
  uint8_t id() const { return table[ct::kId]; }
};

class Wx250sBusEmulator {
 public:
  explicit Wx250sBusEmulator(const EmulatorOptions& options, absl::Time start = absl::Now());

  // Advances the motion to `now` and executes one instruction packet, returning the bytes
  // to send back (zero, one or several status packets; fault injection applied).
  std::vector<uint8_t> Handle(const RawPacket& packet, absl::Time now);

  // A packet that arrived with a bad CRC and names `id`: that servo's CRC error status (error
  // 3), as a real servo answers; nothing for broadcast or an absent servo.
  std::vector<uint8_t> HandleCorrupt(uint8_t id, absl::Time now);
  // How long the last Handle/HandleCorrupt's replies wait on the servos' Return Delay Times.
  absl::Duration last_reply_delay() const { return last_reply_delay_; }

  // Advances the motion (position response, gripper travel, scheduled faults) to `now`.
  void Advance(absl::Time now);

  // True from options.silent_after for options.silent_for: no replies, nothing executed.
  bool Silent(absl::Time now) const;

  // Digital-twin coupling (DxlTwin): the arm's joint angles (rad) as the primaries' shafts
  // show them through the mounting; the gripper's Goal PWM (0 while its torque is off).
  std::array<double, 6> JointAnglesRad() const;
  int GripperPwm() const;
  // Puts the arm at `q_rad` (every servo's shaft, shadows with their primary; goals follow for
  // servos without torque), e.g. to match a simulated arm before the driver connects.
  void SetJointAnglesRad(const std::array<double, 6>& q_rad);
  // Something between the fingers (width m; 0 = nothing): they stop at its half width.
  void SetGripperObstacleWidth(double width_m) { options_.gripper_object_width_m = width_m; }
  // Fault injection at a moment the caller picks rather than at a fixed time after start (the
  // emulator binary's SIGUSR1/SIGUSR2, so that a test can fault the arm mid-task): servo `id`
  // raises its overload hardware error at `now` (again, if it raised one before); the bus is
  // silent from `now` for `silent_for`.
  void RaiseHardwareError(int id, absl::Time now);
  void SilenceFrom(absl::Time now, absl::Duration silent_for);

  // The servo with ID `id` (nullptr if none). For tests and introspection.
  const EmulatedServo* servo(uint8_t id) const;
  // A control table field of servo `id` (little-endian, 1/2/4 bytes); 0 if none.
  uint32_t ReadField(uint8_t id, uint16_t address, int size) const;
  const EmulatorStats& stats() const { return stats_; }

 private:
  EmulatedServo* MutableServo(uint8_t id);
  // Executes a write of `data` at `address`; returns the status error number (0 = ok).
  uint8_t ApplyWrite(EmulatedServo& s, uint16_t address, std::span<const uint8_t> data,
                     bool via_secondary);
  uint8_t ErrorByte(const EmulatedServo& s, uint8_t number) const;
  void Reboot(EmulatedServo& s);
  void Reply(std::vector<uint8_t>& out, const EmulatedServo& s, uint8_t error,
             std::span<const uint8_t> data);
  bool Answers(const EmulatedServo& s, uint8_t instruction) const;
  void RefreshPresent(EmulatedServo& s);
  absl::Duration ReturnDelay(const EmulatedServo& s) const;

  EmulatorOptions options_;
  absl::Time start_;
  absl::Time last_advance_;
  std::vector<EmulatedServo> servos_;
  std::mt19937 rng_;
  EmulatorStats stats_;
  absl::Duration last_reply_delay_ = absl::ZeroDuration();
};

// Serves a Wx250sBusEmulator on a terminal from a background thread.
class EmulatorServer {
 public:
  // Creates a pseudo-terminal pair (posix_openpt, raw mode); clients open device_path().
  // UNAVAILABLE if no pty can be created.
  static absl::StatusOr<std::unique_ptr<EmulatorServer>> CreatePty(const EmulatorOptions& options);
  // Serves on an existing tty (e.g. one end of a null-modem pair) at `baud`; errors as
  // SerialPort::Open.
  static absl::StatusOr<std::unique_ptr<EmulatorServer>> OpenDevice(const std::string& path,
                                                                    int baud,
                                                                    const EmulatorOptions& options);
  ~EmulatorServer();
  EmulatorServer(const EmulatorServer&) = delete;
  EmulatorServer& operator=(const EmulatorServer&) = delete;

  // The path clients open (the pty slave, or the device).
  const std::string& device_path() const { return device_path_; }

  // Starts / stops the serving thread. Stop() is idempotent and joins.
  void Start();
  void Stop();
  // Serves on the calling thread until `stop` becomes true. UNAVAILABLE on an I/O error.
  absl::Status Serve(const std::atomic<bool>& stop);

  // Runs `f` on the emulator under its lock, mutable (DxlTwin).
  template <typename F>
  auto WithMutableEmulator(F&& f) {
    std::lock_guard<std::mutex> lock(mu_);
    return f(emulator_);
  }
  // Runs `f` on the emulator under its lock (introspection from tests).
  template <typename F>
  auto WithEmulator(F&& f) {
    std::lock_guard<std::mutex> lock(mu_);
    return f(static_cast<const Wx250sBusEmulator&>(emulator_));
  }

 private:
  EmulatorServer(int fd, int slave_fd, std::string path, const EmulatorOptions& options);
  int fd_;
  int slave_fd_;  // kept open on a pty so the master never sees a hang-up between clients
  std::string device_path_;
  EmulatorOptions options_;
  std::mutex mu_;
  Wx250sBusEmulator emulator_;
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

}  // namespace clasp::dynamixel
