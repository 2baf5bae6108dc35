#include "services/coordinator/grpc/coordinator_service.h"

#include <cmath>
#include <condition_variable>
#include <mutex>
#include <thread>

#include "absl/cleanup/cleanup.h"
#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "google/protobuf/util/time_util.h"
#include "services/common/grpc/status_conversion.h"
#include "services/common/status_macros.h"

namespace clasp::coordinator {
namespace {

using google::protobuf::util::TimeUtil;

// Bounds on request fields, checked before anything else is done with a request (the client
// strings' bounds are the task manager's: kMaxClientIdBytes and friends).
constexpr int kMaxTaskIdBytes = 64;        // ValidateTaskId's bound; ours are "task-" + 16 hex
constexpr int kMaxLabelBytes = 64;         // class names are at most 14 bytes
constexpr int kMaxSceneObjects = 10;       // the simulator's bound on a scene
constexpr int kMaxSceneLabels = 15;        // one per object class
constexpr int64_t kMaxDeadlineS = 604800;  // 7 days: a sort of 30 objects takes minutes

absl::Status CheckLength(const std::string& field, const std::string& value, int limit_bytes) {
  if (static_cast<int64_t>(value.size()) <= limit_bytes) return absl::OkStatus();
  return absl::InvalidArgumentError(
      absl::StrCat(field, " is ", value.size(), " bytes long (limit ", limit_bytes, ")"));
}

absl::Status CheckFinite(const std::string& field, double value) {
  if (std::isfinite(value)) return absl::OkStatus();
  return absl::InvalidArgumentError(absl::StrCat(field, " must be finite, got ", value));
}

// A task id as the coordinator makes them; the length is checked before the characters so an
// error never quotes more than a prefix.
absl::Status CheckTaskId(const std::string& task_id) {
  if (task_id.empty()) return absl::InvalidArgumentError("task_id is required");
  RETURN_IF_ERROR(CheckLength("task_id", task_id, kMaxTaskIdBytes));
  if (!ValidateTaskId(task_id).ok()) {
    return absl::InvalidArgumentError(absl::StrCat("task_id ", QuoteForMessage(task_id),
                                                   " has a character other than letters, "
                                                   "digits, '-' and '_'"));
  }
  return absl::OkStatus();
}

google::protobuf::Timestamp ToTimestamp(absl::Time t) {
  if (t == absl::InfinitePast() || t == absl::InfiniteFuture()) return {};
  return TimeUtil::NanosecondsToTimestamp(absl::ToUnixNanos(t));
}

v1::TaskState ToProtoState(TaskState s) { return static_cast<v1::TaskState>(static_cast<int>(s)); }

std::string ToLowerStage(EventStage stage) {
  // EventStageName gives the canonical snake_case name.
  return EventStageName(stage);
}

v1::Task ToProtoTask(const TaskRecord& r) {
  v1::Task t;
  t.set_task_id(r.id);
  t.set_instruction(r.spec.instruction);
  t.set_state(ToProtoState(r.state));
  t.set_reason(r.reason);
  t.set_attempts(r.attempts);
  t.set_policy(r.spec.policy == Policy::kStreaming ? v1::POLICY_STREAMING : v1::POLICY_ASYNC);
  t.set_robot(r.spec.robot);
  *t.mutable_created_time() = ToTimestamp(r.created);
  *t.mutable_updated_time() =
      ToTimestamp(r.finished != absl::InfinitePast() ? r.finished
                  : r.started != absl::InfinitePast() ? r.started
                                                      : r.created);
  *t.mutable_started_time() = ToTimestamp(r.started);
  *t.mutable_finished_time() = ToTimestamp(r.finished);
  *t.mutable_deadline() = ToTimestamp(r.spec.deadline);
  t.set_objects_placed(r.objects_placed);
  t.set_objects_total(r.objects_total);
  t.set_client_id(r.spec.client_id);
  return t;
}

v1::TaskEvent ToProtoEvent(const TaskEvent& e) {
  v1::TaskEvent out;
  out.set_task_id(e.task_id);
  out.set_sequence(e.sequence);
  out.set_stage(ToLowerStage(e.stage));
  out.set_attempt(e.attempt);
  out.set_object_index(e.object_index);
  *out.mutable_start_time() = ToTimestamp(e.start);
  *out.mutable_end_time() = ToTimestamp(e.end);
  out.set_inputs(e.inputs);
  out.set_decision(e.decision);
  out.set_verdict(static_cast<v1::Verdict>(static_cast<int>(e.verdict)));
  out.set_rationale(e.rationale);
  for (const std::string& id : e.image_ids) out.add_image_refs(id);
  out.set_status_code(static_cast<int>(e.code));
  out.set_message(e.message);
  out.set_speculative(e.speculative);
  out.set_server_compute_s(e.server_compute_s);
  out.set_task_state(ToProtoState(e.task_state));
  return out;
}

absl::Status CheckLabel(const std::string& field, const std::string& label) {
  RETURN_IF_ERROR(CheckLength(field, label, kMaxLabelBytes));
  if (ObjectClassFromName(label) == ObjectClass::kUnknown) {
    return absl::InvalidArgumentError(
        absl::StrCat(field, ": unknown class ", QuoteForMessage(label)));
  }
  return absl::OkStatus();
}

// Class names, counts and finite numbers are checked here so that a bad scene is refused at
// submission, not when the task starts; positions are the simulator's to check.
absl::Status ValidateScene(const v1::RobotSpec& robot) {
  if (!v1::SensingProfile_IsValid(robot.sensing_profile())) {
    return absl::InvalidArgumentError(
        absl::StrCat("robot.sensing_profile: unknown value ", robot.sensing_profile()));
  }
  if (robot.has_sim_random()) {
    const v1::RandomScene& random = robot.sim_random();
    if (random.num_objects() < 0 || random.num_objects() > kMaxSceneObjects) {
      return absl::InvalidArgumentError(absl::StrCat("robot.sim_random.num_objects must be in 0..",
                                                     kMaxSceneObjects, ", got ",
                                                     random.num_objects()));
    }
    if (random.labels_size() > kMaxSceneLabels) {
      return absl::InvalidArgumentError(absl::StrCat("robot.sim_random.labels has ",
                                                     random.labels_size(), " entries (limit ",
                                                     kMaxSceneLabels, ")"));
    }
    for (int i = 0; i < random.labels_size(); ++i) {
      RETURN_IF_ERROR(
          CheckLabel(absl::StrCat("robot.sim_random.labels[", i, "]"), random.labels(i)));
    }
  }
  if (robot.has_sim_spec()) {
    const v1::SceneSpec& spec = robot.sim_spec();
    if (spec.objects_size() > kMaxSceneObjects) {
      return absl::InvalidArgumentError(absl::StrCat("robot.sim_spec.objects has ",
                                                     spec.objects_size(), " entries (limit ",
                                                     kMaxSceneObjects, ")"));
    }
    for (int i = 0; i < spec.objects_size(); ++i) {
      const v1::ObjectPlacement& o = spec.objects(i);
      const std::string field = absl::StrCat("robot.sim_spec.objects[", i, "]");
      RETURN_IF_ERROR(CheckLabel(field + ".label", o.label()));
      RETURN_IF_ERROR(CheckFinite(field + ".x_m", o.x_m()));
      RETURN_IF_ERROR(CheckFinite(field + ".y_m", o.y_m()));
      RETURN_IF_ERROR(CheckFinite(field + ".yaw_rad", o.yaw_rad()));
    }
  }
  return absl::OkStatus();
}

// Every field's shape and bound, before the request is turned into a task (the task manager
// then checks what depends on its configuration: instruction length, max_attempts, robot).
absl::Status ValidateSubmitRequest(const v1::SubmitTaskRequest& request) {
  if (!v1::Policy_IsValid(request.policy())) {
    return absl::InvalidArgumentError(
        absl::StrCat("policy ", static_cast<int>(request.policy()),
                     " is not one of POLICY_UNSPECIFIED, POLICY_STREAMING, POLICY_ASYNC"));
  }
  RETURN_IF_ERROR(CheckLength("client_id", request.client_id(), kMaxClientIdBytes));
  RETURN_IF_ERROR(
      CheckLength("idempotency_key", request.idempotency_key(), kMaxIdempotencyKeyBytes));
  RETURN_IF_ERROR(CheckLength("robot.name", request.robot().name(), kMaxRobotNameBytes));
  if (request.has_deadline()) {
    const int64_t seconds = request.deadline().seconds();
    const int32_t nanos = request.deadline().nanos();
    if (seconds < 0 || nanos < 0) {
      return absl::InvalidArgumentError(
          absl::StrCat("deadline must be >= 0, got ", seconds, " s ", nanos, " ns"));
    }
    if (nanos > 999'999'999) {
      return absl::InvalidArgumentError(
          absl::StrCat("deadline.nanos must be in [0, 999999999], got ", nanos));
    }
    if (seconds > kMaxDeadlineS) {
      return absl::InvalidArgumentError(
          absl::StrCat("deadline must be at most ", kMaxDeadlineS, " s, got ", seconds, " s"));
    }
  }
  return ValidateScene(request.robot());
}

}  // namespace

CoordinatorServiceImpl::CoordinatorServiceImpl(absl::Duration default_deadline)
    : default_deadline_(default_deadline) {}

absl::StatusOr<TaskManager*> CoordinatorServiceImpl::Manager() const {
  TaskManager* m = manager_.load();
  if (m == nullptr) return absl::UnavailableError("the coordinator is starting; retry");
  return m;
}

absl::StatusOr<std::string> CoordinatorServiceImpl::Submit(const v1::SubmitTaskRequest& request,
                                                           bool* existed) {
  RETURN_IF_ERROR(ValidateSubmitRequest(request));
  const absl::Time now = absl::Now();
  TaskSpec spec;
  spec.instruction = request.instruction();
  spec.max_attempts = request.has_max_attempts() ? request.max_attempts() : 3;
  spec.policy = request.policy() == v1::POLICY_STREAMING ? Policy::kStreaming : Policy::kAsync;
  spec.robot = request.robot().name().empty() ? "sim-0" : request.robot().name();
  spec.client_id = request.client_id();
  spec.idempotency_key = request.idempotency_key();
  // In range (validated above): at most kMaxDeadlineS seconds.
  const absl::Duration deadline =
      absl::Seconds(request.deadline().seconds()) + absl::Nanoseconds(request.deadline().nanos());
  spec.deadline = now + (deadline == absl::ZeroDuration() ? default_deadline_ : deadline);
  if (request.robot().scene_case() != v1::RobotSpec::SCENE_NOT_SET) {
    spec.setup = request.robot().SerializeAsString();
  }
  ASSIGN_OR_RETURN(TaskManager* const manager, Manager());
  ASSIGN_OR_RETURN(std::string id, manager->Submit(spec));
  if (existed != nullptr) {
    absl::StatusOr<TaskRecord> record = manager->Get(id);
    *existed = record.ok() && record->created < now;
  }
  return id;
}

grpc::Status CoordinatorServiceImpl::SubmitTask(grpc::ServerContext* /*context*/,
                                                const v1::SubmitTaskRequest* request,
                                                v1::SubmitTaskResponse* response) {
  return GuardedStatus("SubmitTask", [&]() -> absl::Status {
    bool existed = false;
    ASSIGN_OR_RETURN(const std::string id, Submit(*request, &existed));
    response->set_task_id(id);
    response->set_already_existed(existed);
    return absl::OkStatus();
  });
}

absl::Status CoordinatorServiceImpl::Stream(grpc::ServerContext* context,
                                            const std::string& task_id, int64_t from_sequence,
                                            grpc::ServerWriter<v1::TaskEvent>* writer) {
  ASSIGN_OR_RETURN(TaskManager* const manager, Manager());
  // The watch ends when the task ends, the client goes away, or a write fails.
  CancelToken stop;
  std::mutex done_mu;
  std::condition_variable done_cv;
  bool done = false;
  std::thread watcher([&] {
    std::unique_lock<std::mutex> lock(done_mu);
    while (!done) {
      if (context->IsCancelled()) {
        stop.Cancel();
        return;
      }
      done_cv.wait_for(lock, std::chrono::milliseconds(20));
    }
  });
  // Joined however the watch ends (an exception too: a joinable thread would terminate us);
  // woken at once, so a finished watch does not wait out the poll.
  const absl::Cleanup join_watcher = [&] {
    {
      std::lock_guard<std::mutex> lock(done_mu);
      done = true;
    }
    done_cv.notify_all();
    watcher.join();
  };
  // The task state sent with each event is the one recorded with it (TaskEvent::task_state),
  // not a fresh lookup: the task may have moved on since.
  return manager->Watch(
      task_id, from_sequence,
      [&](const TaskEvent& event) { return writer->Write(ToProtoEvent(event)); }, stop);
}

grpc::Status CoordinatorServiceImpl::WatchTask(grpc::ServerContext* context,
                                               const v1::WatchTaskRequest* request,
                                               grpc::ServerWriter<v1::TaskEvent>* writer) {
  return GuardedStatus("WatchTask", [&]() -> absl::Status {
    RETURN_IF_ERROR(CheckTaskId(request->task_id()));
    if (request->from_sequence() < 0) {
      return absl::InvalidArgumentError(
          absl::StrCat("from_sequence must be >= 0, got ", request->from_sequence()));
    }
    return Stream(context, request->task_id(), request->from_sequence(), writer);
  });
}

grpc::Status CoordinatorServiceImpl::RunTask(grpc::ServerContext* context,
                                             const v1::SubmitTaskRequest* request,
                                             grpc::ServerWriter<v1::TaskEvent>* writer) {
  return GuardedStatus("RunTask", [&]() -> absl::Status {
    ASSIGN_OR_RETURN(const std::string id, Submit(*request, nullptr));
    return Stream(context, id, 0, writer);
  });
}

grpc::Status CoordinatorServiceImpl::GetTask(grpc::ServerContext* /*context*/,
                                             const v1::GetTaskRequest* request,
                                             v1::Task* response) {
  return GuardedStatus("GetTask", [&]() -> absl::Status {
    RETURN_IF_ERROR(CheckTaskId(request->task_id()));
    ASSIGN_OR_RETURN(TaskManager* const manager, Manager());
    ASSIGN_OR_RETURN(const TaskRecord r, manager->Get(request->task_id()));
    *response = ToProtoTask(r);
    return absl::OkStatus();
  });
}

grpc::Status CoordinatorServiceImpl::ListTasks(grpc::ServerContext* /*context*/,
                                               const v1::ListTasksRequest* request,
                                               v1::ListTasksResponse* response) {
  return GuardedStatus("ListTasks", [&]() -> absl::Status {
    if (request->page_size() < 0) {
      return absl::InvalidArgumentError(
          absl::StrCat("page_size must be >= 0, got ", request->page_size()));
    }
    if (!v1::TaskState_IsValid(request->state())) {
      return absl::InvalidArgumentError(
          absl::StrCat("state ", static_cast<int>(request->state()), " is not a TaskState (0..5)"));
    }
    std::optional<TaskState> filter;
    if (request->state() != v1::TASK_STATE_UNSPECIFIED) {
      filter = static_cast<TaskState>(static_cast<int>(request->state()));
    }
    ASSIGN_OR_RETURN(TaskManager* const manager, Manager());
    // The newest page_size tasks (0 or more than kMaxListedTasks: kMaxListedTasks).
    for (const TaskRecord& r : manager->List(filter, request->page_size())) {
      *response->add_tasks() = ToProtoTask(r);
    }
    return absl::OkStatus();
  });
}

grpc::Status CoordinatorServiceImpl::CancelTask(grpc::ServerContext* /*context*/,
                                                const v1::CancelTaskRequest* request,
                                                v1::Task* response) {
  return GuardedStatus("CancelTask", [&]() -> absl::Status {
    RETURN_IF_ERROR(CheckTaskId(request->task_id()));
    ASSIGN_OR_RETURN(TaskManager* const manager, Manager());
    RETURN_IF_ERROR(manager->Cancel(request->task_id()));
    ASSIGN_OR_RETURN(const TaskRecord r, manager->Get(request->task_id()));
    *response = ToProtoTask(r);
    return absl::OkStatus();
  });
}

absl::Status CoordinatorServiceImpl::Artifacts(const std::string& task_id,
                                               v1::TaskArtifacts* response) const {
  RETURN_IF_ERROR(CheckTaskId(task_id));
  ASSIGN_OR_RETURN(TaskManager* const manager, Manager());
  ASSIGN_OR_RETURN(const TaskRecord record, manager->Get(task_id));
  // The events stored so far (up to the record's last sequence, so a running task's watch
  // returns at once).
  std::vector<TaskEvent> events;
  if (record.last_sequence > 0) {
    RETURN_IF_ERROR(manager->Watch(task_id, 0, [&](const TaskEvent& e) {
      events.push_back(e);
      return e.sequence < record.last_sequence;
    }));
  }
  std::vector<StoredAttempt> attempts;
  if (ArtifactStore* const store = artifacts_.load(); store != nullptr) {
    // A task that just ended may still have its last frames in the writer's queue.
    if (IsTerminal(record.state)) store->Flush(absl::Seconds(5));
    ASSIGN_OR_RETURN(attempts, store->Load(task_id));
  }
  EpisodeInfo info;
  info.task_id = task_id;
  info.instruction = record.spec.instruction;
  info.state = TaskStateName(record.state);
  info.reason = record.reason;
  info.policy = PolicyName(record.spec.policy);
  info.robot = record.spec.robot;
  info.max_attempts = record.spec.max_attempts;
  ASSIGN_OR_RETURN(std::vector<Artifact> artifacts, RenderTaskArtifacts(info, attempts, events));
  response->set_task_id(task_id);
  response->set_attempts_kept(static_cast<int>(attempts.size()));
  for (Artifact& a : artifacts) {
    v1::Artifact* out = response->add_artifacts();
    out->set_name(a.name);
    out->set_media_type(a.media_type);
    out->set_content(std::move(a.content));
    out->set_object_index(a.object_index);
    out->set_attempt(a.attempt);
  }
  return absl::OkStatus();
}

grpc::Status CoordinatorServiceImpl::GetTaskArtifacts(grpc::ServerContext* /*context*/,
                                                      const v1::GetTaskArtifactsRequest* request,
                                                      v1::TaskArtifacts* response) {
  return GuardedStatus("GetTaskArtifacts", [&] { return Artifacts(request->task_id(), response); });
}

}  // namespace clasp::coordinator
