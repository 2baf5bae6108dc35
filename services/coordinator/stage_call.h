#pragma once
// Resilience around one stage call: a per-call deadline (never beyond the task's), bounded
// retries with exponential backoff for UNAVAILABLE, cancellation between tries, and error
// messages that name the stage.

#include <algorithm>
#include <string>
#include <type_traits>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "absl/time/time.h"
#include "services/coordinator/cancel.h"

namespace clasp::coordinator {

// The defaults ride out a downstream service restart: 0.1 + 0.2 + 0.4 + 0.8 + 1.6 s = 3.1 s of
// backoff, longer than a CLASP service takes to start (< 1 s on the reference machine).
struct RetryPolicy {
  int max_tries = 6;  // total tries including the first, >= 1
  absl::Duration initial_backoff = absl::Milliseconds(100);
  double multiplier = 2.0;
  absl::Duration max_backoff = absl::Seconds(2);
};

namespace internal {
inline const absl::Status& StatusOf(const absl::Status& s) { return s; }
template <typename T>
const absl::Status& StatusOf(const absl::StatusOr<T>& s) {
  return s.status();
}
}  // namespace internal

// Calls fn(deadline) where deadline = min(now + timeout, task_deadline), retrying while it
// returns UNAVAILABLE, at most policy.max_tries times, sleeping initial_backoff * multiplier^k
// (capped at max_backoff) between tries. `fn` returns absl::Status or absl::StatusOr<T>.
// Failure statuses keep their code and get the stage name in front of the message:
//   CANCELLED "<stage>: cancelled" when `cancel` fires before or between tries;
//   DEADLINE_EXCEEDED "<stage>: task deadline passed" when the task deadline is already over;
//   DEADLINE_EXCEEDED "<stage>: no answer within <timeout>: ..." when the call timed out;
//   UNAVAILABLE "<stage>: unavailable after N tries: ..." when retries ran out.
template <typename Fn>
auto CallStage(const std::string& stage, absl::Duration timeout, absl::Time task_deadline,
               const RetryPolicy& policy, const CancelToken& cancel, Fn&& fn)
    -> std::invoke_result_t<Fn, absl::Time> {
  using R = std::invoke_result_t<Fn, absl::Time>;
  absl::Duration backoff = policy.initial_backoff;
  const int tries = std::max(1, policy.max_tries);
  for (int i = 1;; ++i) {
    if (cancel.cancelled()) return R(absl::CancelledError(absl::StrCat(stage, ": cancelled")));
    const absl::Time now = absl::Now();
    if (now >= task_deadline) {
      return R(absl::DeadlineExceededError(absl::StrCat(stage, ": task deadline passed")));
    }
    const absl::Time deadline = std::min(now + timeout, task_deadline);
    R result = fn(deadline);
    const absl::Status& status = internal::StatusOf(result);
    if (status.ok()) return result;
    if (status.code() == absl::StatusCode::kUnavailable && i < tries) {
      // Transient: back off (cancellably, never past the task deadline) and try again.
      const absl::Duration wait = std::min(backoff, task_deadline - absl::Now());
      if (!cancel.SleepFor(std::max(wait, absl::ZeroDuration()))) {
        return R(absl::CancelledError(absl::StrCat(stage, ": cancelled")));
      }
      backoff = std::min(policy.max_backoff, backoff * policy.multiplier);
      continue;
    }
    switch (status.code()) {
      case absl::StatusCode::kUnavailable:
        return R(absl::UnavailableError(
            absl::StrCat(stage, ": unavailable after ", i, " tries: ", status.message())));
      case absl::StatusCode::kDeadlineExceeded:
        return R(absl::DeadlineExceededError(absl::StrCat(stage, ": no answer within ",
                                                          absl::FormatDuration(deadline - now),
                                                          ": ", status.message())));
      case absl::StatusCode::kCancelled:
        return R(absl::CancelledError(absl::StrCat(stage, ": cancelled")));
      default:
        return R(absl::Status(status.code(), absl::StrCat(stage, ": ", status.message())));
    }
  }
}

}  // namespace clasp::coordinator
