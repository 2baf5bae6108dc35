#include "services/judger/grpc/judger_service.h"

#include <cmath>

#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "services/common/grpc/proto_conversions.h"
#include "services/common/grpc/status_conversion.h"
#include "services/common/status_macros.h"

namespace clasp::judger {
namespace {

absl::StatusOr<Judgement> JudgeProto(const v1::JudgeRequest& request, const JudgerConfig& config) {
  if (!request.has_before()) return absl::InvalidArgumentError("before is required");
  if (!request.has_after()) return absl::InvalidArgumentError("after is required");
  // The request outlives the judgement: its raw images are used in place, uncopied.
  ASSIGN_OR_RETURN(const Scene before,
                   FromProtoScene(request.before(), "before", /*borrow_raw=*/true));
  ASSIGN_OR_RETURN(const Scene after,
                   FromProtoScene(request.after(), "after", /*borrow_raw=*/true));
  JudgeInput input;
  input.before = &before;
  input.after = &after;
  ASSIGN_OR_RETURN(input.decision, FromProtoDecision(request.decision(), "decision"));
  // 0 = not reported; otherwise a jaw opening the gripper can have (0..0.1 m).
  const double opening_m = request.final_opening_m();
  if (!std::isfinite(opening_m) || opening_m < 0.0 || opening_m > 0.1) {
    return absl::InvalidArgumentError(
        absl::StrCat("final_opening_m must be in [0, 0.1] m (0 = unknown), got ", opening_m));
  }
  if (opening_m > 0.0) input.final_opening_m = opening_m;
  // Issue 11: the controller's outcome; a value this build does not know is refused, not
  // read as "not reported".
  const int outcome = static_cast<int>(request.execution_outcome());
  if (outcome < 0 || outcome > kMaxExecutionOutcome) {
    return absl::InvalidArgumentError(absl::StrCat("execution_outcome: unknown outcome ", outcome));
  }
  input.execution_outcome = ExecutionOutcomeFromInt(outcome);
  input.execution_message = request.execution_message();
  for (int i = 0; i < request.zones_size(); ++i) {
    ASSIGN_OR_RETURN(Zone z, FromProtoZone(request.zones(i), "zones[" + std::to_string(i) + "]"));
    input.zones.push_back(std::move(z));
  }
  return clasp::judger::Judge(input, config);
}

}  // namespace

grpc::Status JudgerServiceImpl::Judge(grpc::ServerContext* /*context*/,
                                      const v1::JudgeRequest* request,
                                      v1::JudgeResponse* response) {
  return GuardedStatus("Judge", [&]() -> absl::Status {
    const absl::Time start = absl::Now();
    ASSIGN_OR_RETURN(const Judgement judgement, JudgeProto(*request, config_));
    *response->mutable_judgement() = ToProtoJudgement(judgement);
    response->set_server_compute_s(absl::ToDoubleSeconds(absl::Now() - start));
    return absl::OkStatus();
  });
}

}  // namespace clasp::judger
