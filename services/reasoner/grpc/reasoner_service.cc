#include "services/reasoner/grpc/reasoner_service.h"

#include <string>

#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "services/common/grpc/proto_conversions.h"
#include "services/common/grpc/status_conversion.h"
#include "services/common/status_macros.h"

namespace clasp::reasoner {
namespace {

// A request translated to the library's inputs.
struct ReasonInputs {
  Scene scene;
  FeedbackMemory memory;
  const Reasoner* reasoner = nullptr;
};

absl::StatusOr<ReasonInputs> Translate(const v1::ReasonRequest& request, const Reasoner* analytic,
                                       const Reasoner* vlm, Backend default_backend) {
  ReasonInputs in;
  if (!request.has_scene()) return absl::InvalidArgumentError("scene is required");
  // The request outlives the call: its raw images are used in place, uncopied.
  ASSIGN_OR_RETURN(in.scene, FromProtoScene(request.scene(), "scene", /*borrow_raw=*/true));
  // Each feedback entry is recorded against the scene it was reasoned on.
  for (int i = 0; i < request.memory_size(); ++i) {
    const v1::FeedbackEntry& entry = request.memory(i);
    const std::string field = absl::StrCat("memory[", i, "]");
    ASSIGN_OR_RETURN(const GraspDecision decision,
                     FromProtoDecision(entry.decision(), field + ".decision"));
    Scene before_storage;
    const Scene* before = &in.scene;
    if (entry.has_before()) {
      ASSIGN_OR_RETURN(before_storage,
                       FromProtoScene(entry.before(), field + ".before", /*borrow_raw=*/true));
      before = &before_storage;
    }
    ASSIGN_OR_RETURN(const Judgement judgement,
                     FromProtoJudgement(entry.judgement(), field + ".judgement"));
    if (absl::Status s = in.memory.Record(*before, decision, judgement); !s.ok()) {
      return absl::Status(s.code(), absl::StrCat(field, ": ", s.message()));
    }
  }
  if (!v1::ReasonerBackend_IsValid(request.backend())) {
    return absl::InvalidArgumentError(
        absl::StrCat("backend: unknown reasoner backend ", request.backend()));
  }
  Backend backend = default_backend;
  if (request.backend() == v1::REASONER_BACKEND_ANALYTIC) backend = Backend::kAnalytic;
  if (request.backend() == v1::REASONER_BACKEND_VLM) backend = Backend::kVlm;
  in.reasoner = backend == Backend::kVlm ? vlm : analytic;
  if (in.reasoner == nullptr) {
    return absl::FailedPreconditionError(
        "backend: the VLM backend is not configured on this server (start it with --vlm_base_url)");
  }
  return in;
}

ReasonOptions OptionsFor(grpc::ServerContext* context) {
  ReasonOptions options;
  const auto deadline = context->deadline();
  if (deadline != std::chrono::system_clock::time_point::max()) {
    options.deadline = absl::FromChrono(deadline);
  }
  options.cancelled = [context] { return context->IsCancelled(); };
  return options;
}

}  // namespace

ReasonerServiceImpl::ReasonerServiceImpl(std::unique_ptr<Reasoner> analytic,
                                         std::unique_ptr<Reasoner> vlm, Backend default_backend)
    : analytic_(std::move(analytic)), vlm_(std::move(vlm)), default_backend_(default_backend) {}

std::unique_ptr<ReasonerServiceImpl> ReasonerServiceImpl::AnalyticOnly() {
  auto analytic = Reasoner::Create(ReasonerConfig{});
  return std::make_unique<ReasonerServiceImpl>(std::move(analytic).value(), nullptr,
                                               Backend::kAnalytic);
}

grpc::Status ReasonerServiceImpl::Reason(grpc::ServerContext* context,
                                         const v1::ReasonRequest* request,
                                         v1::ReasonResponse* response) {
  return GuardedStatus("Reason", [&]() -> absl::Status {
    const absl::Time start = absl::Now();
    ASSIGN_OR_RETURN(const ReasonInputs in,
                     Translate(*request, analytic_.get(), vlm_.get(), default_backend_));
    ASSIGN_OR_RETURN(const GraspDecision decision,
                     in.reasoner->Reason(in.scene, request->target_id(), request->instruction(),
                                         in.memory, OptionsFor(context)));
    *response->mutable_decision() = ToProtoDecision(decision);
    response->set_server_compute_s(absl::ToDoubleSeconds(absl::Now() - start));
    return absl::OkStatus();
  });
}

grpc::Status ReasonerServiceImpl::ReasonStream(grpc::ServerContext* context,
                                               const v1::ReasonRequest* request,
                                               grpc::ServerWriter<v1::ReasonStreamEvent>* writer) {
  return GuardedStatus("ReasonStream", [&]() -> absl::Status {
    ASSIGN_OR_RETURN(const ReasonInputs in,
                     Translate(*request, analytic_.get(), vlm_.get(), default_backend_));
    // Candidates stream as they are scored; a failed write (client gone) stops the search.
    auto on_event = [writer](const ReasonEvent& event) {
      if (event.kind != ReasonEvent::Kind::kCandidate) return true;
      v1::ReasonStreamEvent out;
      v1::ScoredCandidate* c = out.mutable_candidate();
      c->mutable_grasp()->mutable_p1()->set_u_px(event.candidate.grasp.p1_px.x());
      c->mutable_grasp()->mutable_p1()->set_v_px(event.candidate.grasp.p1_px.y());
      c->mutable_grasp()->mutable_p2()->set_u_px(event.candidate.grasp.p2_px.x());
      c->mutable_grasp()->mutable_p2()->set_v_px(event.candidate.grasp.p2_px.y());
      c->set_energy(event.candidate.terms.total);
      c->set_feasible(true);
      c->set_reason(event.candidate.affordance);
      return writer->Write(out);
    };
    ASSIGN_OR_RETURN(
        const GraspDecision decision,
        in.reasoner->ReasonStream(in.scene, request->target_id(), request->instruction(), in.memory,
                                  OptionsFor(context), on_event));
    v1::ReasonStreamEvent last;
    *last.mutable_decision() = ToProtoDecision(decision);
    writer->Write(last);
    return absl::OkStatus();
  });
}

}  // namespace clasp::reasoner
