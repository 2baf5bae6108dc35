#pragma once
// Real robots from a robots file (docs/REAL_ROBOT.md): each names its controller, its camera
// source, its calibration file and the category zones on its table, and optionally the rest
// of its cell (clasp.v1.Cell's JSON form, over DefaultCell()). The coordinator reads the file
// given by --robots_file; a task whose RobotSpec.name is a configured robot runs on it, beside
// the simulated robots "sim-0" ... which stay as they are.
//
// {"robots": [{
//    "name": "desk-arm",                        // [A-Za-z0-9._-]{1,64}, not "sim-..."
//    "controller": "192.168.1.20:50052",        // its clasp-controller (--arm=dynamixel)
//    "camera": {"source": "v4l2:/dev/video0",   // or video:FILE, images:DIR, sim:SESSION
//               "width_px": 640, "height_px": 480, "loop": true},
//    "calibration_file": "desk-arm.calibration.json",  // relative to the robots file
//    "zones": [{"name": "toys", "category": "CATEGORY_TOYS",
//               "center_m": {"x": 0.1, "y": 0.35}, "size_m": {"x": 0.2, "y": 0.15}}],
//    "cell": {"table": {...}, ...}              // optional; or the zones in cell.zones
// }]}
//
// The camera lives in the robot's stage, not behind a CameraService: see docs/REAL_ROBOT.md.
//
// The digital twin (docs/REAL_ROBOT.md "The digital twin"): camera source "sim:SESSION" renders
// simulator session SESSION on the coordinator's --simulator, RGB-D, with the calibrated camera
// the simulator reports in every frame (so no calibration_file; width_px and height_px are
// required). Its controller is a clasp-controller --arm=dynamixel on a clasp-dxl-emulator
// coupled to the same session (--sim, --sim_session): the real driver moves the simulated arm.

#include <atomic>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "grpcpp/channel.h"
#include "services/camera/calibration_file.h"
#include "services/camera/camera_source.h"
#include "services/common/cell/cell.h"
#include "services/common/grpc/tls.h"
#include "services/coordinator/grpc/grpc_stages.h"
#include "services/coordinator/stages.h"

namespace clasp::coordinator {

struct RobotConfig {
  std::string name;
  std::string controller_address;
  camera::CameraSourceSpec camera;
  std::string calibration_file;           // as resolved against the robots file's folder
  camera::CameraCalibration calibration;  // read from calibration_file; has X_BC
  // Camera source "sim:SESSION" (a digital twin): the simulator session the camera renders;
  // `camera` then holds only its size, and calibration_file/calibration are unset.
  std::string sim_session;
  std::vector<Zone> zones;  // in the base frame, on the table
  cell::Cell cell;          // DefaultCell() with the file's fields over it
};

// Parses a robots file's text; relative paths are taken from `base_dir`. Reads each
// calibration file. INVALID_ARGUMENT whose message starts with the field, e.g.
// "robots[0].camera.source: ...", "robots[1].zones[0].size_m: ...", "robots[0].name: 'a' is
// configured twice", "robots[0].calibration_file: x.json: cannot open", for an unknown or
// missing field, a bad value, a calibration without X_BC or one whose size differs from the
// camera's requested size, zones given twice or not at all, or a cell ValidateCell refuses.
absl::StatusOr<std::vector<RobotConfig>> ParseRobotsJson(const std::string& text,
                                                         const std::string& base_dir);
// Reads the file and parses it (INVALID_ARGUMENT "cannot read" for a missing file).
absl::StatusOr<std::vector<RobotConfig>> LoadRobotsFile(const std::string& path);

// A real camera as the loop's Camera: a frame from the source, corrected for lens distortion,
// with the calibration's camera model and the robot's zones. RGB only (Frame::depth empty):
// perception then takes its RGB-only pathway (table colour model, rays cut with the table
// plane) and the controller's Pix2Base the table plane. Thread-safe (one capture at a time).
class SourceCamera final : public Camera {
 public:
  // FAILED_PRECONDITION from Undistorter::Create or a calibration without X_BC.
  static absl::StatusOr<std::unique_ptr<SourceCamera>> Create(
      std::string robot_name, std::unique_ptr<camera::CameraSource> source,
      const camera::CameraCalibration& calibration, std::vector<Zone> zones);
  // DEADLINE_EXCEEDED / CANCELLED before grabbing; the source's errors (UNAVAILABLE for a
  // camera that gives no frame); FAILED_PRECONDITION for a frame of another size than the
  // calibration's (the driver chose another mode: fix camera.width_px/height_px).
  absl::StatusOr<Frame> Capture(absl::Time deadline, const CancelToken& cancel) override;

 private:
  SourceCamera(std::string robot_name, std::unique_ptr<camera::CameraSource> source,
               camera::Undistorter undistorter, CameraModel model, std::vector<Zone> zones);
  const std::string robot_name_;
  const camera::Undistorter undistorter_;
  const CameraModel model_;
  const std::vector<Zone> zones_;
  std::mutex mu_;
  std::unique_ptr<camera::CameraSource> source_;  // guarded by mu_
  int captures_ = 0;                              // guarded by mu_
};

// The stages of a real robot: its SourceCamera (opened here; a SimCamera on
// channels.simulator for a twin's "sim:SESSION"), perception, reasoner and judger
// over the shared channels, and a GrpcController on `controller` (the robot's own
// clasp-controller, no simulator session). It takes no scene setup; its world (a real table)
// outlives a coordinator restart. Errors from OpenCameraSource and SourceCamera::Create,
// prefixed with "robot <name>: camera".
absl::StatusOr<RobotStages> RealRobotStages(const RobotConfig& config,
                                            const ServiceChannels& channels,
                                            std::shared_ptr<grpc::Channel> controller);

// Loads `robots_file` and adds each robot's stages to setup->configured_robots, its
// controller channel secured per `controller_security` (the --tls_* flags and
// --controller_token_file). The first error, e.g. "robots[0].camera.source: ..." or "robot
// desk-arm: camera: v4l2:/dev/video0: no such device"; nothing is added then.
absl::Status AddConfiguredRobots(const std::string& robots_file, const ServiceChannels& channels,
                                 const ChannelSecurity& controller_security,
                                 CoordinatorSetup* setup);

}  // namespace clasp::coordinator
