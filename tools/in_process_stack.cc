#include "tools/in_process_stack.h"

#include <utility>

#include "services/common/status_macros.h"

namespace clasp {

InProcessStack::InProcessStack(InProcessStackOptions options)
    // The controller's arms are created on their session's first request, by when the
    // server runs and self_ is set.
    : controller_(
          [this](const std::string& session) -> absl::StatusOr<std::unique_ptr<controller::Arm>> {
            auto arm = std::make_unique<controller::SimArm>(self_, session);
            RETURN_IF_ERROR(arm->Connect());
            return arm;
          },
          std::move(options.controller)),
      perception_(std::move(options.perceiver), perception::PerceptionBackend::kGeometric),
      reasoner_(reasoner::ReasonerServiceImpl::AnalyticOnly()),
      coordinator_(options.default_task_deadline),
      server_(std::move(options.server)) {
  server_.AddService(&simulator_, "clasp.v1.SimulatorService");
  server_.AddService(&controller_, "clasp.v1.ControllerService");
  server_.AddService(&perception_, "clasp.v1.PerceptionService");
  server_.AddService(reasoner_.get(), "clasp.v1.ReasonerService");
  server_.AddService(&judger_, "clasp.v1.JudgerService");
  server_.AddService(&coordinator_, "clasp.v1.CoordinatorService");
}

absl::StatusOr<std::unique_ptr<InProcessStack>> InProcessStack::Start(
    InProcessStackOptions options) {
  std::unique_ptr<InProcessStack> stack(new InProcessStack(std::move(options)));
  RETURN_IF_ERROR(stack->server_.Start());
  stack->self_ = stack->server_.InProcessChannel();
  return stack;
}

}  // namespace clasp
