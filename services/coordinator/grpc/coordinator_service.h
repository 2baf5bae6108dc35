#pragma once
// gRPC adapter of the coordinator: clasp.v1.CoordinatorService over TaskManager.

#include <atomic>
#include <memory>

#include "clasp/v1/coordinator.grpc.pb.h"
#include "services/coordinator/artifacts.h"
#include "services/coordinator/task_manager.h"

namespace clasp::coordinator {

class CoordinatorServiceImpl final : public v1::CoordinatorService::Service {
 public:
  // `default_deadline` applies to tasks that set none. Until SetManager() every call is
  // UNAVAILABLE ("starting"): the stack starts its server before the coordinator's robots
  // (simulator sessions) exist.
  explicit CoordinatorServiceImpl(absl::Duration default_deadline);

  // The task manager to serve; must outlive the service.
  void SetManager(TaskManager* manager) { manager_.store(manager); }
  // The store of kept frames that GetTaskArtifacts renders from (the one the task manager's
  // loops record into); must outlive the service. Unset: GetTaskArtifacts returns summaries
  // only.
  void SetArtifacts(ArtifactStore* store) { artifacts_.store(store); }

  grpc::Status SubmitTask(grpc::ServerContext* context, const v1::SubmitTaskRequest* request,
                          v1::SubmitTaskResponse* response) override;
  grpc::Status WatchTask(grpc::ServerContext* context, const v1::WatchTaskRequest* request,
                         grpc::ServerWriter<v1::TaskEvent>* writer) override;
  grpc::Status RunTask(grpc::ServerContext* context, const v1::SubmitTaskRequest* request,
                       grpc::ServerWriter<v1::TaskEvent>* writer) override;
  grpc::Status GetTask(grpc::ServerContext* context, const v1::GetTaskRequest* request,
                       v1::Task* response) override;
  grpc::Status ListTasks(grpc::ServerContext* context, const v1::ListTasksRequest* request,
                         v1::ListTasksResponse* response) override;
  grpc::Status CancelTask(grpc::ServerContext* context, const v1::CancelTaskRequest* request,
                          v1::Task* response) override;
  grpc::Status GetTaskArtifacts(grpc::ServerContext* context,
                                const v1::GetTaskArtifactsRequest* request,
                                v1::TaskArtifacts* response) override;

 private:
  absl::StatusOr<TaskManager*> Manager() const;
  absl::StatusOr<std::string> Submit(const v1::SubmitTaskRequest& request, bool* existed);
  absl::Status Stream(grpc::ServerContext* context, const std::string& task_id,
                      int64_t from_sequence, grpc::ServerWriter<v1::TaskEvent>* writer);

  absl::Status Artifacts(const std::string& task_id, v1::TaskArtifacts* response) const;

  std::atomic<TaskManager*> manager_{nullptr};
  std::atomic<ArtifactStore*> artifacts_{nullptr};
  const absl::Duration default_deadline_;
};

}  // namespace clasp::coordinator
