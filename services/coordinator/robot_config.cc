#include "services/coordinator/robot_config.h"

#include <cstring>
#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>
#include <utility>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "absl/time/clock.h"
#include "clasp/v1/cell.pb.h"
#include "google/protobuf/util/json_util.h"
#include "nlohmann/json.hpp"
#include "services/common/grpc/cell_conversions.h"
#include "services/common/grpc/proto_conversions.h"
#include "services/common/grpc/server.h"
#include "services/common/status_macros.h"
#include "spdlog/spdlog.h"

namespace clasp::coordinator {
namespace {

using json = nlohmann::json;

// Camera source of a digital twin: "sim:SESSION", a session of the coordinator's simulator.
constexpr char kSimSourcePrefix[] = "sim:";

absl::Status Bad(const std::string& field, const std::string& what) {
  return absl::InvalidArgumentError(absl::StrCat(field, ": ", what));
}

// Refuses keys outside `known`: a misspelt field would otherwise be silently ignored.
absl::Status OnlyKnownKeys(const json& object, const std::set<std::string>& known,
                           const std::string& field) {
  for (auto it = object.begin(); it != object.end(); ++it) {
    if (known.count(it.key()) == 0) {
      return Bad(absl::StrCat(field, ".", it.key()),
                 absl::StrCat("unknown field (known: ", absl::StrJoin(known, ", "), ")"));
    }
  }
  return absl::OkStatus();
}

absl::StatusOr<std::string> String(const json& object, const std::string& key,
                                   const std::string& field) {
  if (!object.contains(key)) return Bad(absl::StrCat(field, ".", key), "missing");
  if (!object.at(key).is_string() || object.at(key).get<std::string>().empty()) {
    return Bad(absl::StrCat(field, ".", key), "must be a non-empty string");
  }
  return object.at(key).get<std::string>();
}

// A JSON value parsed as a proto message by protobuf's JSON mapping (the wire names).
template <typename Message>
absl::Status FromJsonValue(const json& value, const std::string& field, Message* message) {
  const google::protobuf::util::Status s =
      google::protobuf::util::JsonStringToMessage(value.dump(), message);
  if (!s.ok()) return Bad(field, std::string(s.message()));
  return absl::OkStatus();
}

absl::StatusOr<std::vector<Zone>> ZonesFrom(const json& list, const std::string& field) {
  if (!list.is_array() || list.empty()) return Bad(field, "must be a non-empty list of zones");
  std::vector<Zone> zones;
  for (size_t i = 0; i < list.size(); ++i) {
    const std::string f = absl::StrCat(field, "[", i, "]");
    v1::Zone message;
    RETURN_IF_ERROR(FromJsonValue(list[i], f, &message));
    ASSIGN_OR_RETURN(Zone zone, FromProtoZone(message, f));
    if (zone.category == Category::kUnknown) {
      return Bad(absl::StrCat(f, ".category"),
                 "unknown: give CATEGORY_TOYS, CATEGORY_BLOCKS or CATEGORY_TOOLS (or name the "
                 "zone toys, blocks or tools)");
    }
    zones.push_back(std::move(zone));
  }
  return zones;
}

bool ValidName(const std::string& name) {
  if (name.empty() || name.size() > 64) return false;
  for (char c : name) {
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '.' || c == '_' || c == '-')) {
      return false;
    }
  }
  return true;
}

// camera: {"source": "...", "width_px": W, "height_px": H, "loop": true}
absl::StatusOr<camera::CameraSourceSpec> CameraFrom(const json& r, const std::string& field) {
  const std::string cf = field + ".camera";
  if (!r.contains("camera") || !r.at("camera").is_object()) {
    return Bad(cf, "missing or not an object");
  }
  const json& cam = r.at("camera");
  RETURN_IF_ERROR(OnlyKnownKeys(cam, {"source", "width_px", "height_px", "loop"}, cf));
  ASSIGN_OR_RETURN(std::string source, String(cam, "source", cf));
  camera::CameraSourceSpec spec;
  if (absl::StartsWith(source, kSimSourcePrefix)) {
    // A digital twin's camera (RobotConfig::sim_session): the session id as the location.
    spec.location = source.substr(std::strlen(kSimSourcePrefix));
    if (spec.location.empty()) {
      return Bad(cf + ".source", "sim: needs a simulator session id (sim:SESSION)");
    }
  } else {
    ASSIGN_OR_RETURN(spec, camera::ParseCameraSource(source, cf + ".source"));
  }
  for (auto [key, dst] :
       {std::pair<const char*, int*>{"width_px", &spec.width_px}, {"height_px", &spec.height_px}}) {
    if (!cam.contains(key)) continue;
    if (!cam.at(key).is_number_integer() || cam.at(key).get<int>() < 1 ||
        cam.at(key).get<int>() > 4096) {
      return Bad(absl::StrCat(cf, ".", key), "must be an integer in [1, 4096]");
    }
    *dst = cam.at(key).get<int>();
  }
  if (cam.contains("loop")) {
    if (!cam.at("loop").is_boolean()) return Bad(cf + ".loop", "must be true or false");
    spec.loop = cam.at("loop").get<bool>();
  }
  return spec;
}

// Relative locations are the robots file's neighbours.
std::string Resolve(const std::string& base_dir, const std::string& p) {
  const std::filesystem::path path(p);
  return path.is_absolute() || base_dir.empty() ? p
                                                : (std::filesystem::path(base_dir) / path).string();
}

// The cell: DefaultCell() with the file's fields over it; the zones once, beside it or in it.
absl::Status CellAndZones(const json& r, const std::string& field, RobotConfig* out) {
  RobotConfig& c = *out;
  v1::Cell cell = ToProtoCell(cell::DefaultCell());
  bool cell_has_zones = false;
  if (r.contains("cell")) {
    v1::Cell given;
    RETURN_IF_ERROR(FromJsonValue(r.at("cell"), field + ".cell", &given));
    cell_has_zones = given.zones_size() > 0;
    if (cell_has_zones) cell.clear_zones();
    cell.MergeFrom(given);
  }
  if (r.contains("zones") && cell_has_zones) {
    return Bad(field + ".zones", "given twice (also in cell.zones): keep one");
  }
  if (r.contains("zones")) {
    ASSIGN_OR_RETURN(c.zones, ZonesFrom(r.at("zones"), field + ".zones"));
    // On the table (the cell's, as merged): named here, where the user wrote them.
    const Eigen::Vector2d table_min(cell.table().table_min_m().x(), cell.table().table_min_m().y());
    const Eigen::Vector2d table_max(cell.table().table_max_m().x(), cell.table().table_max_m().y());
    for (size_t i = 0; i < c.zones.size(); ++i) {
      const Eigen::Vector2d& p = c.zones[i].center_B;
      if ((p.array() < table_min.array()).any() || (p.array() > table_max.array()).any()) {
        return Bad(
            absl::StrCat(field, ".zones[", i, "].center_m"),
            absl::StrCat("(", p.x(), ", ", p.y(), ") m is not on the table [", table_min.x(), ", ",
                         table_max.x(), "] x [", table_min.y(), ", ", table_max.y(), "] m"));
      }
    }
    cell.clear_zones();
    for (const Zone& z : c.zones) *cell.add_zones() = ToProtoZone(z);
  } else if (cell_has_zones) {
    json zones = json::array();
    for (const auto& z : r.at("cell").at("zones")) zones.push_back(z);
    ASSIGN_OR_RETURN(c.zones, ZonesFrom(zones, field + ".cell.zones"));
  } else {
    return Bad(field + ".zones",
               "missing: the category zones on the real table, in the base frame");
  }
  ASSIGN_OR_RETURN(c.cell, FromProtoCell(cell, field + ".cell"));
  if (absl::Status s = cell::ValidateCell(c.cell); !s.ok()) {
    return Bad(field + ".cell", std::string(s.message()));
  }
  return absl::OkStatus();
}

absl::StatusOr<RobotConfig> RobotFrom(const json& r, const std::string& field,
                                      const std::string& base_dir) {
  if (!r.is_object()) return Bad(field, "must be an object");
  RETURN_IF_ERROR(OnlyKnownKeys(
      r, {"name", "controller", "camera", "calibration_file", "zones", "cell"}, field));
  RobotConfig c;
  ASSIGN_OR_RETURN(c.name, String(r, "name", field));
  if (!ValidName(c.name)) {
    return Bad(field + ".name", absl::StrCat("'", c.name, "' is not [A-Za-z0-9._-]{1,64}"));
  }
  if (absl::StartsWith(c.name, "sim-")) {
    return Bad(field + ".name", absl::StrCat("'", c.name, "': sim-N names the simulated robots"));
  }
  ASSIGN_OR_RETURN(c.controller_address, String(r, "controller", field));

  ASSIGN_OR_RETURN(c.camera, CameraFrom(r, field));
  const std::string cf = field + ".camera";
  if (absl::StartsWith(r.at("camera").at("source").get<std::string>(), kSimSourcePrefix)) {
    // The twin: the simulator reports its calibrated camera with every rendered frame, so a
    // calibration file would be a second, possibly different, statement of the same fact.
    c.sim_session = c.camera.location;
    if (r.contains("calibration_file")) {
      return Bad(field + ".calibration_file",
                 "not for a sim: camera (the simulator reports its calibrated camera)");
    }
    if (c.camera.width_px == 0 || c.camera.height_px == 0) {
      return Bad(cf, "a sim: camera needs width_px and height_px (the size it renders at)");
    }
    RETURN_IF_ERROR(CellAndZones(r, field, &c));
    return c;
  }
  if (c.camera.kind != camera::CameraSourceSpec::Kind::kV4l2) {
    c.camera.location = Resolve(base_dir, c.camera.location);
  }

  // calibration_file: read now, so that a bad one stops the coordinator at startup.
  ASSIGN_OR_RETURN(std::string calibration, String(r, "calibration_file", field));
  c.calibration_file = Resolve(base_dir, calibration);
  absl::StatusOr<camera::CameraCalibration> read = camera::ReadCalibrationFile(c.calibration_file);
  if (!read.ok()) return Bad(field + ".calibration_file", std::string(read.status().message()));
  c.calibration = *std::move(read);
  if (!c.calibration.X_BC) {
    return Bad(
        field + ".calibration_file",
        absl::StrCat(c.calibration_file,
                     " has no X_BC (run clasp-calibrate with --table and --board_origin_m)"));
  }
  const PinholeIntrinsics& k = c.calibration.intrinsics;
  if ((c.camera.width_px > 0 && c.camera.width_px != k.width_px) ||
      (c.camera.height_px > 0 && c.camera.height_px != k.height_px)) {
    return Bad(cf, absl::StrCat("asks for ", c.camera.width_px, "x", c.camera.height_px,
                                " px but the calibration is ", k.width_px, "x", k.height_px));
  }

  RETURN_IF_ERROR(CellAndZones(r, field, &c));
  return c;
}

}  // namespace

absl::StatusOr<std::vector<RobotConfig>> ParseRobotsJson(const std::string& text,
                                                         const std::string& base_dir) {
  const json j = json::parse(text, nullptr, /*allow_exceptions=*/false);
  if (j.is_discarded()) return Bad("robots file", "not JSON");
  if (!j.is_object()) return Bad("robots file", "must be an object {\"robots\": [...]}");
  RETURN_IF_ERROR(OnlyKnownKeys(j, {"robots"}, "robots file"));
  if (!j.contains("robots") || !j.at("robots").is_array() || j.at("robots").empty()) {
    return Bad("robots", "missing or not a non-empty list");
  }
  std::vector<RobotConfig> robots;
  std::set<std::string> names;
  for (size_t i = 0; i < j.at("robots").size(); ++i) {
    const std::string field = absl::StrCat("robots[", i, "]");
    ASSIGN_OR_RETURN(RobotConfig robot, RobotFrom(j.at("robots")[i], field, base_dir));
    if (!names.insert(robot.name).second) {
      return Bad(field + ".name", absl::StrCat("'", robot.name, "' is configured twice"));
    }
    robots.push_back(std::move(robot));
  }
  return robots;
}

absl::StatusOr<std::vector<RobotConfig>> LoadRobotsFile(const std::string& path) {
  std::ifstream in(path);
  if (!in) return Bad(path, "cannot read");
  std::stringstream text;
  text << in.rdbuf();
  return ParseRobotsJson(text.str(), std::filesystem::path(path).parent_path().string());
}

absl::StatusOr<std::unique_ptr<SourceCamera>> SourceCamera::Create(
    std::string robot_name, std::unique_ptr<camera::CameraSource> source,
    const camera::CameraCalibration& calibration, std::vector<Zone> zones) {
  ASSIGN_OR_RETURN(CameraModel model, calibration.Model());
  ASSIGN_OR_RETURN(camera::Undistorter undistorter, camera::Undistorter::Create(calibration));
  return std::unique_ptr<SourceCamera>(new SourceCamera(
      std::move(robot_name), std::move(source), std::move(undistorter), model, std::move(zones)));
}

SourceCamera::SourceCamera(std::string robot_name, std::unique_ptr<camera::CameraSource> source,
                           camera::Undistorter undistorter, CameraModel model,
                           std::vector<Zone> zones)
    : robot_name_(std::move(robot_name)),
      undistorter_(std::move(undistorter)),
      model_(model),
      zones_(std::move(zones)),
      source_(std::move(source)) {}

absl::StatusOr<Frame> SourceCamera::Capture(absl::Time deadline, const CancelToken& cancel) {
  if (cancel.cancelled()) return absl::CancelledError("capture: cancelled");
  if (absl::Now() >= deadline) return absl::DeadlineExceededError("capture: deadline passed");
  std::lock_guard<std::mutex> lock(mu_);
  ASSIGN_OR_RETURN(cv::Mat raw, source_->Grab());
  const absl::Time stamp = absl::Now();
  absl::StatusOr<cv::Mat> rgb = undistorter_.Apply(raw);
  if (!rgb.ok()) {
    return absl::FailedPreconditionError(
        absl::StrCat("capture: ", source_->Describe(), ": ", rgb.status().message(),
                     " (set camera.width_px/height_px, or calibrate at this size)"));
  }
  Frame frame;
  // Unique across coordinator restarts too: the stored artifacts are keyed by it.
  frame.image_id =
      absl::StrCat(robot_name_, "/frame-", absl::ToUnixMillis(stamp), "-", ++captures_);
  frame.rgb = *std::move(rgb);
  frame.camera = model_;
  frame.zones = zones_;
  frame.stamp = stamp;
  return frame;
}

absl::StatusOr<RobotStages> RealRobotStages(const RobotConfig& config,
                                            const ServiceChannels& channels,
                                            std::shared_ptr<grpc::Channel> controller) {
  RobotStages stages;
  stages.robot_name = config.name;
  if (!config.sim_session.empty()) {
    // The digital twin: RGB-D frames of the session, as a simulated robot's, but driven
    // through this robot's own controller (the real driver on the emulated servos). The
    // session is the twin's table; the test or operator sets its scene, not a task.
    if (channels.simulator == nullptr) {
      return absl::FailedPreconditionError(absl::StrCat("robot ", config.name,
                                                        ": camera: sim:", config.sim_session,
                                                        " needs the coordinator's --simulator"));
    }
    stages.camera =
        std::make_shared<SimCamera>(channels.simulator, config.sim_session, config.camera.width_px,
                                    config.camera.height_px, config.zones);
  } else {
    absl::StatusOr<std::unique_ptr<camera::CameraSource>> source =
        camera::OpenCameraSource(config.camera);
    if (!source.ok()) {
      return absl::Status(
          source.status().code(),
          absl::StrCat("robot ", config.name, ": camera: ", source.status().message()));
    }
    absl::StatusOr<std::unique_ptr<SourceCamera>> cam =
        SourceCamera::Create(config.name, *std::move(source), config.calibration, config.zones);
    if (!cam.ok()) {
      return absl::Status(cam.status().code(), absl::StrCat("robot ", config.name,
                                                            ": camera: ", cam.status().message()));
    }
    stages.camera = std::shared_ptr<SourceCamera>(std::move(cam).value());
  }
  stages.perception = std::make_shared<GrpcPerception>(channels.perception);
  stages.reasoner = std::make_shared<GrpcReasoner>(channels.reasoner);
  stages.judger = std::make_shared<GrpcJudger>(channels.judger);
  stages.controller = std::make_shared<GrpcController>(std::move(controller), "");
  // The paper's camera looks down from above: the placed object is seen past the arm only
  // once it is back asleep.
  stages.view_clear_after = MotionPhase::kSleep;
  // A real table (or the twin's session) is still there after a coordinator restart; no
  // scene setup (prepare unset).
  stages.world_kept_across_restart = true;
  return stages;
}

absl::Status AddConfiguredRobots(const std::string& robots_file, const ServiceChannels& channels,
                                 const ChannelSecurity& controller_security,
                                 CoordinatorSetup* setup) {
  ASSIGN_OR_RETURN(std::vector<RobotConfig> configs, LoadRobotsFile(robots_file));
  std::vector<RobotStages> robots;
  for (size_t i = 0; i < configs.size(); ++i) {
    const RobotConfig& config = configs[i];
    absl::StatusOr<std::shared_ptr<grpc::Channel>> controller =
        MakeChannel(config.controller_address, controller_security);
    if (!controller.ok()) {
      return Bad(absl::StrCat("robots[", i, "].controller"),
                 std::string(controller.status().message()));
    }
    ASSIGN_OR_RETURN(RobotStages stages, RealRobotStages(config, channels, *std::move(controller)));
    if (!config.sim_session.empty()) {
      spdlog::info("twin robot {}: controller {}, camera sim:{} ({}x{} px), {} zones", config.name,
                   config.controller_address, config.sim_session, config.camera.width_px,
                   config.camera.height_px, config.zones.size());
      robots.push_back(std::move(stages));
      continue;
    }
    const Eigen::Vector3d p_BC = config.calibration.X_BC->translation();
    spdlog::info(
        "real robot {}: controller {}, camera {}, p_BC ({:.3f}, {:.3f}, {:.3f}) m, {} zones",
        config.name, config.controller_address, config.camera.location, p_BC.x(), p_BC.y(),
        p_BC.z(), config.zones.size());
    robots.push_back(std::move(stages));
  }
  setup->configured_robots.insert(setup->configured_robots.end(), robots.begin(), robots.end());
  return absl::OkStatus();
}

}  // namespace clasp::coordinator
