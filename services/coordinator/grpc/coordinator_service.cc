#include "services/coordinator/grpc/coordinator_service.h"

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
  return out;
}

// Class names are checked here so that a bad scene is refused at submission, not when the
// task starts; positions are the simulator's to check.
absl::Status ValidateScene(const v1::RobotSpec& robot) {
  for (int i = 0; i < robot.sim_random().labels_size(); ++i) {
    if (ObjectClassFromName(robot.sim_random().labels(i)) == ObjectClass::kUnknown) {
      return absl::InvalidArgumentError(absl::StrCat("robot.sim_random.labels[", i,
                                                     "]: unknown class '",
                                                     robot.sim_random().labels(i), "'"));
    }
  }
  if (robot.has_sim_random() &&
      (robot.sim_random().num_objects() < 0 || robot.sim_random().num_objects() > 10)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "robot.sim_random.num_objects must be in 0..10, got ", robot.sim_random().num_objects()));
  }
  for (int i = 0; i < robot.sim_spec().objects_size(); ++i) {
    if (ObjectClassFromName(robot.sim_spec().objects(i).label()) == ObjectClass::kUnknown) {
      return absl::InvalidArgumentError(absl::StrCat("robot.sim_spec.objects[", i,
                                                     "].label: unknown class '",
                                                     robot.sim_spec().objects(i).label(), "'"));
    }
  }
  return absl::OkStatus();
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
  const absl::Time now = absl::Now();
  TaskSpec spec;
  spec.instruction = request.instruction();
  spec.max_attempts = request.has_max_attempts() ? request.max_attempts() : 3;
  spec.policy = request.policy() == v1::POLICY_STREAMING ? Policy::kStreaming : Policy::kAsync;
  spec.robot = request.robot().name().empty() ? "sim-0" : request.robot().name();
  spec.client_id = request.client_id();
  spec.idempotency_key = request.idempotency_key();
  if (request.has_deadline()) {
    const int64_t ms = TimeUtil::DurationToMilliseconds(request.deadline());
    if (ms < 0) {
      return absl::InvalidArgumentError(absl::StrCat("deadline must be >= 0, got ", ms, " ms"));
    }
    spec.deadline = now + (ms == 0 ? default_deadline_ : absl::Milliseconds(ms));
  } else {
    spec.deadline = now + default_deadline_;
  }
  if (request.robot().scene_case() != v1::RobotSpec::SCENE_NOT_SET) {
    RETURN_IF_ERROR(ValidateScene(request.robot()));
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
  std::atomic<bool> done{false};
  std::thread watcher([&] {
    while (!done.load()) {
      if (context->IsCancelled()) {
        stop.Cancel();
        return;
      }
      absl::SleepFor(absl::Milliseconds(20));
    }
  });
  // Joined however the watch ends (an exception too: a joinable thread would terminate us).
  const absl::Cleanup join_watcher = [&] {
    done.store(true);
    watcher.join();
  };
  return manager->Watch(
      task_id, from_sequence,
      [&](const TaskEvent& event) {
        v1::TaskEvent out = ToProtoEvent(event);
        if (absl::StatusOr<TaskRecord> r = manager->Get(task_id); r.ok()) {
          out.set_task_state(ToProtoState(r->state));
        }
        return writer->Write(out);
      },
      stop);
}

grpc::Status CoordinatorServiceImpl::WatchTask(grpc::ServerContext* context,
                                               const v1::WatchTaskRequest* request,
                                               grpc::ServerWriter<v1::TaskEvent>* writer) {
  return GuardedStatus("WatchTask", [&]() -> absl::Status {
    if (request->task_id().empty()) return absl::InvalidArgumentError("task_id is required");
    if (request->from_sequence() < 0) {
      return absl::InvalidArgumentError("from_sequence must be >= 0");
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
    if (request->task_id().empty()) return absl::InvalidArgumentError("task_id is required");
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
    if (request->page_size() < 0) return absl::InvalidArgumentError("page_size must be >= 0");
    std::optional<TaskState> filter;
    const int state = static_cast<int>(request->state());
    if (state >= 1 && state <= 5) filter = static_cast<TaskState>(state);
    ASSIGN_OR_RETURN(TaskManager* const manager, Manager());
    const std::vector<TaskRecord> records = manager->List(filter);
    for (const TaskRecord& r : records) {
      if (request->page_size() > 0 && response->tasks_size() >= request->page_size()) break;
      *response->add_tasks() = ToProtoTask(r);
    }
    return absl::OkStatus();
  });
}

grpc::Status CoordinatorServiceImpl::CancelTask(grpc::ServerContext* /*context*/,
                                                const v1::CancelTaskRequest* request,
                                                v1::Task* response) {
  return GuardedStatus("CancelTask", [&]() -> absl::Status {
    if (request->task_id().empty()) return absl::InvalidArgumentError("task_id is required");
    ASSIGN_OR_RETURN(TaskManager* const manager, Manager());
    RETURN_IF_ERROR(manager->Cancel(request->task_id()));
    ASSIGN_OR_RETURN(const TaskRecord r, manager->Get(request->task_id()));
    *response = ToProtoTask(r);
    return absl::OkStatus();
  });
}

absl::Status CoordinatorServiceImpl::Artifacts(const std::string& task_id,
                                               v1::TaskArtifacts* response) const {
  RETURN_IF_ERROR(ValidateTaskId(task_id));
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
