#pragma once
// A small fixed pool of worker threads running posted jobs in FIFO order. The ASYNC policy
// runs the reasoner, the judger and speculative perception on it; the task manager shares one
// pool among all running tasks.

#include <condition_variable>
#include <deque>
#include <functional>
#include <future>
#include <memory>
#include <mutex>
#include <thread>
#include <type_traits>
#include <vector>

namespace clasp::coordinator {

class WorkerPool {
 public:
  // Starts `num_threads` workers (at least 1).
  explicit WorkerPool(int num_threads);
  // Runs every job already posted, then joins the workers.
  ~WorkerPool();
  WorkerPool(const WorkerPool&) = delete;
  WorkerPool& operator=(const WorkerPool&) = delete;

  // Queues `job`; it runs on some worker after every job posted before it has started.
  // Jobs must not block waiting for jobs posted after them.
  void Post(std::function<void()> job);

  // Queues `fn` and returns a future for its result.
  template <typename Fn>
  auto Submit(Fn fn) -> std::future<std::invoke_result_t<Fn>> {
    using R = std::invoke_result_t<Fn>;
    auto task = std::make_shared<std::packaged_task<R()>>(std::move(fn));
    std::future<R> result = task->get_future();
    Post([task] { (*task)(); });
    return result;
  }

  int num_threads() const { return static_cast<int>(threads_.size()); }

 private:
  void Run();

  std::mutex mu_;
  std::condition_variable cv_;
  std::deque<std::function<void()>> jobs_;
  bool stopping_ = false;
  std::vector<std::thread> threads_;
};

}  // namespace clasp::coordinator
