#pragma once
// A thread-safe EventSink that keeps every event, for tests and the benchmark.

#include <mutex>
#include <vector>

#include "services/coordinator/task_event.h"

namespace clasp::coordinator::fakes {

class RecordingSink : public EventSink {
 public:
  void Emit(TaskEvent event) override {
    std::lock_guard<std::mutex> lock(mu_);
    events_.push_back(std::move(event));
  }
  std::vector<TaskEvent> events() const {
    std::lock_guard<std::mutex> lock(mu_);
    return events_;
  }

 private:
  mutable std::mutex mu_;
  std::vector<TaskEvent> events_;
};

}  // namespace clasp::coordinator::fakes
