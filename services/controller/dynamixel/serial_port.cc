#include "services/controller/dynamixel/serial_port.h"

#include <fcntl.h>
#include <poll.h>
#include <sys/file.h>
#include <sys/ioctl.h>
#include <termios.h>
#include <unistd.h>

#include <cerrno>
#include <climits>
#include <cstdio>
#include <cstdlib>
#include <cstring>

#include "absl/strings/str_cat.h"

namespace clasp::dynamixel {
namespace {

// Standard termios rates (Linux <termios.h>).
speed_t BaudConstant(int baud) {
  switch (baud) {
    case 9600:
      return B9600;
    case 19200:
      return B19200;
    case 38400:
      return B38400;
    case 57600:
      return B57600;
    case 115200:
      return B115200;
    case 230400:
      return B230400;
    case 460800:
      return B460800;
    case 500000:
      return B500000;
    case 576000:
      return B576000;
    case 921600:
      return B921600;
    case 1000000:
      return B1000000;
    case 1152000:
      return B1152000;
    case 1500000:
      return B1500000;
    case 2000000:
      return B2000000;
    case 2500000:
      return B2500000;
    case 3000000:
      return B3000000;
    case 3500000:
      return B3500000;
    case 4000000:
      return B4000000;
    default:
      return B0;
  }
}

std::string Errno() { return std::strerror(errno); }

int PollMs(absl::Duration timeout) {
  if (timeout <= absl::ZeroDuration()) return 0;
  // Round up so a sub-millisecond timeout still waits.
  return static_cast<int>(absl::ToInt64Microseconds(timeout + absl::Microseconds(999)) / 1000);
}

}  // namespace

absl::Duration TransmitTime(size_t bytes, int baud) {
  if (baud <= 0) return absl::ZeroDuration();
  return absl::Nanoseconds(static_cast<int64_t>(bytes) * 10 * 1'000'000'000LL / baud);
}

bool IsSupportedBaud(int baud) { return BaudConstant(baud) != B0; }

absl::Status ConfigureRawTerminal(int fd, int baud, const std::string& name) {
  const speed_t speed = BaudConstant(baud);
  if (speed == B0) {
    return absl::InvalidArgumentError(absl::StrCat("unsupported baud rate ", baud, " for ", name));
  }
  termios tio{};
  if (tcgetattr(fd, &tio) != 0) {
    return absl::InvalidArgumentError(
        absl::StrCat(name, " is not a terminal (tcgetattr: ", Errno(), ")"));
  }
  // Raw: Dynamixel packets contain 0x0A, 0x0D, 0x11, 0x13 which a cooked tty would mangle.
  cfmakeraw(&tio);
  tio.c_cflag |= CLOCAL | CREAD;
  tio.c_cflag &= ~(CSTOPB | PARENB | CRTSCTS);
  tio.c_cc[VMIN] = 0;
  tio.c_cc[VTIME] = 0;
  cfsetispeed(&tio, speed);
  cfsetospeed(&tio, speed);
  if (tcsetattr(fd, TCSANOW, &tio) != 0) {
    return absl::UnavailableError(absl::StrCat("cannot configure ", name, ": ", Errno()));
  }
  tcflush(fd, TCIOFLUSH);
  return absl::OkStatus();
}

absl::Status WriteAllFd(int fd, std::span<const uint8_t> bytes, absl::Duration timeout,
                        const std::string& name) {
  const absl::Time deadline = absl::Now() + timeout;
  size_t done = 0;
  while (done < bytes.size()) {
    const ssize_t n = ::write(fd, bytes.data() + done, bytes.size() - done);
    if (n > 0) {
      done += static_cast<size_t>(n);
      continue;
    }
    if (n < 0 && errno != EAGAIN && errno != EWOULDBLOCK && errno != EINTR) {
      return absl::UnavailableError(absl::StrCat("write to ", name, " failed: ", Errno()));
    }
    const absl::Duration left = deadline - absl::Now();
    if (left <= absl::ZeroDuration()) {
      return absl::UnavailableError(absl::StrCat("write to ", name, " timed out after ", done,
                                                 " of ", bytes.size(), " bytes"));
    }
    pollfd pfd{fd, POLLOUT, 0};
    ::poll(&pfd, 1, PollMs(left));
  }
  return absl::OkStatus();
}

absl::StatusOr<size_t> ReadSomeFd(int fd, std::span<uint8_t> buffer, absl::Duration timeout,
                                  const std::string& name) {
  const absl::Time deadline = absl::Now() + timeout;
  while (true) {
    const ssize_t n = ::read(fd, buffer.data(), buffer.size());
    if (n > 0) return static_cast<size_t>(n);
    if (n < 0 && errno != EAGAIN && errno != EWOULDBLOCK && errno != EINTR) {
      return absl::UnavailableError(absl::StrCat("read from ", name, " failed: ", Errno()));
    }
    const absl::Duration left = deadline - absl::Now();
    if (left <= absl::ZeroDuration()) return 0;
    pollfd pfd{fd, POLLIN, 0};
    const int r = ::poll(&pfd, 1, PollMs(left));
    if (r < 0 && errno != EINTR) {
      return absl::UnavailableError(absl::StrCat("poll on ", name, " failed: ", Errno()));
    }
    if (r > 0 && (pfd.revents & (POLLERR | POLLNVAL))) {
      return absl::UnavailableError(absl::StrCat(name, " reported an I/O error"));
    }
    if (r > 0 && (pfd.revents & POLLHUP) && !(pfd.revents & POLLIN)) {
      return absl::UnavailableError(absl::StrCat(name, " hung up (device gone)"));
    }
  }
}

std::optional<LatencyTimer> ReadLatencyTimer(const std::string& path,
                                             const std::string& sysfs_root) {
  char resolved[PATH_MAX];
  if (::realpath(path.c_str(), resolved) == nullptr) return std::nullopt;
  std::string tty = resolved;
  tty = tty.substr(tty.find_last_of('/') + 1);
  const std::string file =
      absl::StrCat(sysfs_root, "/bus/usb-serial/devices/", tty, "/latency_timer");
  std::FILE* f = std::fopen(file.c_str(), "r");
  if (f == nullptr) return std::nullopt;
  int ms = -1;
  const int n = std::fscanf(f, "%d", &ms);
  std::fclose(f);
  if (n != 1 || ms < 0 || ms > 255) return std::nullopt;
  return LatencyTimer{file, absl::Milliseconds(ms)};
}

absl::StatusOr<std::unique_ptr<SerialPort>> SerialPort::Open(const std::string& path, int baud) {
  if (!IsSupportedBaud(baud)) {
    return absl::InvalidArgumentError(
        absl::StrCat("unsupported baud rate ", baud, " for serial port ", path));
  }
  const int fd = ::open(path.c_str(), O_RDWR | O_NOCTTY | O_NONBLOCK | O_CLOEXEC);
  if (fd < 0) {
    const int err = errno;
    const std::string what = absl::StrCat("cannot open serial port ", path, ": ", Errno());
    if (err == ENOENT || err == ENODEV || err == ENXIO) return absl::NotFoundError(what);
    if (err == EACCES || err == EPERM) return absl::PermissionDeniedError(what);
    return absl::UnavailableError(what);
  }
  // One owner per bus: a second process would interleave packets.
  if (::flock(fd, LOCK_EX | LOCK_NB) != 0) {
    ::close(fd);
    return absl::UnavailableError(
        absl::StrCat("serial port ", path, " is busy (locked by another process)"));
  }
  if (!::isatty(fd)) {
    ::close(fd);
    return absl::InvalidArgumentError(absl::StrCat(path, " is not a terminal device"));
  }
  if (absl::Status s = ConfigureRawTerminal(fd, baud, path); !s.ok()) {
    ::close(fd);
    return s;
  }
  return std::unique_ptr<SerialPort>(new SerialPort(fd, path, baud));
}

SerialPort::~SerialPort() {
  if (fd_ >= 0) ::close(fd_);
}

absl::Status SerialPort::Write(std::span<const uint8_t> bytes, absl::Duration timeout) {
  return WriteAllFd(fd_, bytes, timeout, path_);
}

absl::StatusOr<size_t> SerialPort::Read(std::span<uint8_t> buffer, absl::Duration timeout) {
  return ReadSomeFd(fd_, buffer, timeout, path_);
}

void SerialPort::DiscardInput() { tcflush(fd_, TCIFLUSH); }

}  // namespace clasp::dynamixel
