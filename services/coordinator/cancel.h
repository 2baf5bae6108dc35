#pragma once
// Cooperative cancellation shared by the closed loop, its speculative background work and the
// stage implementations. A token is cheap to copy; copies share one state.

#include <atomic>
#include <memory>

#include "absl/time/time.h"

namespace clasp::coordinator {

class CancelToken {
 public:
  // A fresh token that is not cancelled.
  CancelToken();

  // Marks this token (and every child made from it) cancelled. Thread-safe, idempotent.
  void Cancel() const;

  // True once Cancel() was called on this token or on any ancestor.
  bool cancelled() const;

  // A token that is cancelled when this one is, and can also be cancelled on its own without
  // affecting this one (used for speculative work that a verdict may make stale).
  CancelToken Child() const;

  // Sleeps for `d` unless cancelled first (checked at least every 5 ms). Returns true iff
  // the full duration elapsed without cancellation.
  bool SleepFor(absl::Duration d) const;

 private:
  struct State {
    std::atomic<bool> cancelled{false};
    std::shared_ptr<const State> parent;
  };
  explicit CancelToken(std::shared_ptr<State> state) : state_(std::move(state)) {}
  std::shared_ptr<State> state_;
};

}  // namespace clasp::coordinator
