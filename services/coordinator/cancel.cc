#include "services/coordinator/cancel.h"

#include <algorithm>
#include <thread>

#include "absl/time/clock.h"

namespace clasp::coordinator {

CancelToken::CancelToken() : state_(std::make_shared<State>()) {}

void CancelToken::Cancel() const { state_->cancelled.store(true, std::memory_order_release); }

bool CancelToken::cancelled() const {
  for (const State* s = state_.get(); s != nullptr; s = s->parent.get()) {
    if (s->cancelled.load(std::memory_order_acquire)) return true;
  }
  return false;
}

CancelToken CancelToken::Child() const {
  auto child = std::make_shared<State>();
  child->parent = state_;
  return CancelToken(std::move(child));
}

bool CancelToken::SleepFor(absl::Duration d) const {
  const absl::Time end = absl::Now() + d;
  while (!cancelled()) {
    const absl::Duration left = end - absl::Now();
    if (left <= absl::ZeroDuration()) return true;
    absl::SleepFor(std::min(left, absl::Milliseconds(5)));
  }
  return false;
}

}  // namespace clasp::coordinator
