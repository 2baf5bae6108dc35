#pragma once
// Byte transports for the Dynamixel bus: an interface (so tests and the emulator can use a
// pseudo-terminal or an in-memory pipe) and SerialPort, a termios serial port in raw mode.

#include <cstdint>
#include <memory>
#include <optional>
#include <span>
#include <string>
#include <string_view>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/time/time.h"

namespace clasp::dynamixel {

// A half-duplex byte pipe to the servos.
class Transport {
 public:
  virtual ~Transport() = default;

  // Writes all of `bytes` within `timeout`. UNAVAILABLE on an I/O error or if the port
  // does not accept the bytes in time (never blocks longer than `timeout`).
  virtual absl::Status Write(std::span<const uint8_t> bytes, absl::Duration timeout) = 0;

  // Reads whatever is available into `buffer`, waiting up to `timeout` for the first byte.
  // Returns the number of bytes read (0 on timeout). UNAVAILABLE on an I/O error.
  virtual absl::StatusOr<size_t> Read(std::span<uint8_t> buffer, absl::Duration timeout) = 0;

  // Discards bytes received but not yet read (stale replies).
  virtual void DiscardInput() = 0;

  // Line rate in bits per second (used for timeouts: 10 bits per byte, 8N1).
  virtual int baud() const = 0;

  // Human-readable name for messages (the device path).
  virtual std::string name() const = 0;
};

// Time to send `bytes` bytes at `baud` (10 bits per byte: start, 8 data, stop).
absl::Duration TransmitTime(size_t bytes, int baud);

// The USB-serial adapter's latency timer behind a serial device: how long an FTDI chip (the
// U2D2's) holds received bytes before passing them to the host. Linux exposes it as
// /sys/bus/usb-serial/devices/<tty>/latency_timer in ms (stock 16; the udev rule
//   ACTION=="add", SUBSYSTEM=="usb-serial", DRIVERS=="ftdi_sio", ATTR{latency_timer}="1"
// sets 1 ms). `path` may be a symlink (/dev/ttyDXL → ttyUSB0). nullopt when there is no such
// file: not a USB-serial device (a pty, a built-in UART). `sysfs_root` is for tests.
struct LatencyTimer {
  std::string sysfs_path;
  absl::Duration latency;
};
std::optional<LatencyTimer> ReadLatencyTimer(const std::string& path,
                                             const std::string& sysfs_root = "/sys");
// The udev rule text above, for messages.
inline constexpr std::string_view kLatencyTimerUdevRule =
    "ACTION==\"add\", SUBSYSTEM==\"usb-serial\", DRIVERS==\"ftdi_sio\", "
    "ATTR{latency_timer}=\"1\"";

// True if `baud` is one of the standard rates SerialPort supports (9600 ... 4000000,
// including 57600 and 1000000).
bool IsSupportedBaud(int baud);

// A POSIX serial port (a USB-serial adapter such as the U2D2, or a pty slave) configured raw
// (cfmakeraw: no echo, no line editing, no CR/LF mapping, no XON/XOFF), 8N1, CLOCAL,
// non-blocking I/O driven by poll(). The port is locked with flock(LOCK_EX) while open.
class SerialPort : public Transport {
 public:
  // Opens `path` at `baud`. NOT_FOUND if the path does not exist; UNAVAILABLE if it is
  // busy (locked by another process) or cannot be opened/configured; PERMISSION_DENIED if
  // access is refused; INVALID_ARGUMENT for an unsupported baud or a path that is not a
  // terminal. Messages name the path.
  static absl::StatusOr<std::unique_ptr<SerialPort>> Open(const std::string& path, int baud);

  ~SerialPort() override;
  SerialPort(const SerialPort&) = delete;
  SerialPort& operator=(const SerialPort&) = delete;

  absl::Status Write(std::span<const uint8_t> bytes, absl::Duration timeout) override;
  absl::StatusOr<size_t> Read(std::span<uint8_t> buffer, absl::Duration timeout) override;
  void DiscardInput() override;
  int baud() const override { return baud_; }
  std::string name() const override { return path_; }

 private:
  SerialPort(int fd, std::string path, int baud) : fd_(fd), path_(std::move(path)), baud_(baud) {}
  int fd_;
  std::string path_;
  int baud_;
};

// Puts an open terminal fd into raw mode at `baud` (cfmakeraw, 8N1, CLOCAL|CREAD, VMIN=0,
// VTIME=0). INVALID_ARGUMENT for an unsupported baud; UNAVAILABLE if termios fails.
absl::Status ConfigureRawTerminal(int fd, int baud, const std::string& name);

// Writes all bytes to a non-blocking fd within `timeout` (poll for POLLOUT).
absl::Status WriteAllFd(int fd, std::span<const uint8_t> bytes, absl::Duration timeout,
                        const std::string& name);
// Reads available bytes from a non-blocking fd, waiting up to `timeout` (0 = timeout).
absl::StatusOr<size_t> ReadSomeFd(int fd, std::span<uint8_t> buffer, absl::Duration timeout,
                                  const std::string& name);

}  // namespace clasp::dynamixel
