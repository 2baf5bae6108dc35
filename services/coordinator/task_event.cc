#include "services/coordinator/task_event.h"

#include "absl/strings/str_cat.h"
#include "nlohmann/json.hpp"

namespace clasp::coordinator {
namespace {

struct StageName {
  EventStage stage;
  const char* name;
};
constexpr StageName kStageNames[] = {
    {EventStage::kUnspecified, "unspecified"},
    {EventStage::kTaskStarted, "task_started"},
    {EventStage::kObjectStarted, "object_started"},
    {EventStage::kCapture, "capture"},
    {EventStage::kPerceive, "perceive"},
    {EventStage::kReason, "reason"},
    {EventStage::kPlaceTarget, "place_target"},
    {EventStage::kExecute, "execute"},
    {EventStage::kMotionPhase, "motion_phase"},
    {EventStage::kJudge, "judge"},
    {EventStage::kPlacementCheck, "placement_check"},
    {EventStage::kObjectFinished, "object_finished"},
    {EventStage::kSpeculationDiscarded, "speculation_discarded"},
    {EventStage::kSleep, "sleep"},
    {EventStage::kTaskFinished, "task_finished"},
    {EventStage::kTaskResumed, "task_resumed"},
    {EventStage::kMakeRoom, "make_room"},
};

int64_t ToMicros(absl::Time t) {
  if (t == absl::InfinitePast()) return INT64_MIN;
  if (t == absl::InfiniteFuture()) return INT64_MAX;
  return absl::ToUnixMicros(t);
}
absl::Time FromMicros(int64_t us) {
  if (us == INT64_MIN) return absl::InfinitePast();
  if (us == INT64_MAX) return absl::InfiniteFuture();
  return absl::FromUnixMicros(us);
}

}  // namespace

const char* EventStageName(EventStage stage) {
  for (const StageName& s : kStageNames) {
    if (s.stage == stage) return s.name;
  }
  return "unspecified";
}

const char* TaskStateName(TaskState state) {
  switch (state) {
    case TaskState::kUnspecified:
      return "UNSPECIFIED";
    case TaskState::kQueued:
      return "QUEUED";
    case TaskState::kRunning:
      return "RUNNING";
    case TaskState::kSucceeded:
      return "SUCCEEDED";
    case TaskState::kFailed:
      return "FAILED";
    case TaskState::kCancelled:
      return "CANCELLED";
  }
  return "UNKNOWN";
}

bool IsTerminal(TaskState state) {
  return state == TaskState::kSucceeded || state == TaskState::kFailed ||
         state == TaskState::kCancelled;
}

EventStage EventStageFromName(const std::string& name) {
  for (const StageName& s : kStageNames) {
    if (name == s.name) return s.stage;
  }
  return EventStage::kUnspecified;
}

std::string TaskEventToJson(const TaskEvent& e) {
  nlohmann::json j;
  j["sequence"] = e.sequence;
  j["task_id"] = e.task_id;
  j["stage"] = EventStageName(e.stage);
  j["object_index"] = e.object_index;
  j["attempt"] = e.attempt;
  j["start_us"] = ToMicros(e.start);
  j["end_us"] = ToMicros(e.end);
  j["inputs"] = e.inputs;
  j["decision"] = e.decision;
  j["verdict"] = static_cast<int>(e.verdict);
  j["rationale"] = e.rationale;
  j["image_ids"] = e.image_ids;
  j["code"] = static_cast<int>(e.code);
  j["message"] = e.message;
  j["speculative"] = e.speculative;
  j["server_compute_s"] = e.server_compute_s;
  j["task_state"] = static_cast<int>(e.task_state);
  return j.dump();
}

absl::StatusOr<TaskEvent> TaskEventFromJson(const std::string& json) {
  const nlohmann::json j = nlohmann::json::parse(json, nullptr, /*allow_exceptions=*/false);
  if (!j.is_object()) return absl::InvalidArgumentError("event json is not an object");
  TaskEvent e;
  try {
    e.sequence = j.at("sequence").get<int64_t>();
    e.task_id = j.at("task_id").get<std::string>();
    e.stage = EventStageFromName(j.at("stage").get<std::string>());
    e.object_index = j.at("object_index").get<int>();
    e.attempt = j.at("attempt").get<int>();
    e.start = FromMicros(j.at("start_us").get<int64_t>());
    e.end = FromMicros(j.at("end_us").get<int64_t>());
    e.inputs = j.at("inputs").get<std::string>();
    e.decision = j.at("decision").get<std::string>();
    e.verdict = static_cast<Verdict>(j.at("verdict").get<int>());
    e.rationale = j.at("rationale").get<std::string>();
    e.image_ids = j.at("image_ids").get<std::vector<std::string>>();
    e.code = static_cast<absl::StatusCode>(j.at("code").get<int>());
    e.message = j.at("message").get<std::string>();
    e.speculative = j.at("speculative").get<bool>();
    // Absent in events stored before the field existed.
    e.server_compute_s = j.value("server_compute_s", 0.0);
    // Absent in events stored before events carried the task's state.
    const int state = j.value("task_state", 0);
    if (state < 0 || state > static_cast<int>(TaskState::kCancelled)) {
      return absl::InvalidArgumentError(
          absl::StrCat("event json: task_state ", state, " is not known"));
    }
    e.task_state = static_cast<TaskState>(state);
  } catch (const nlohmann::json::exception& ex) {
    return absl::InvalidArgumentError(std::string("event json: ") + ex.what());
  }
  return e;
}

}  // namespace clasp::coordinator
