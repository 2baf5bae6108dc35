// Soak: the whole stack in one process (the services wired as tools/stack_main.cc wires them:
// simulated robots, geometric perception with the committed classifier, analytic reasoner,
// judger, controller over SimArm, the coordinator with its SQLite store and artifact store),
// with one client per simulated robot submitting tasks back to back on seeded random scenes
// for --duration. Every --report_every it prints the tasks done, their outcomes by the
// simulator's ground truth (ScorePlacement: the target, or every object of a sort, in its
// category zone) next to the coordinator's own verdict, the process's RSS, threads and open
// files, and what the task manager holds in memory; at the end, the first report (warm-up)
// against the last. Issue 19: RSS rose ~47 KB per task, linearly, before finished tasks were
// bounded in memory.
//
//   coordinator_soak [--duration=30m] [--report_every=1m] [--robots=4] [--seed=1]
//       [--objects=3] [--sort_every=5] [--artifacts_every=10] [--camera_px=512]
//       [--max_finished_tasks_in_memory=1000] [--data_dir=DIR] [--keep_data]

#include <malloc.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <mutex>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "absl/flags/flag.h"
#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/time/clock.h"
#include "absl/time/time.h"
#include "clasp/v1/coordinator.grpc.pb.h"
#include "clasp/v1/simulator.grpc.pb.h"
#include "services/common/data_files.h"
#include "services/common/grpc/server.h"
#include "services/common/scene.h"
#include "services/common/status_macros.h"
#include "services/coordinator/grpc/coordinator_service.h"
#include "services/coordinator/grpc/grpc_stages.h"
#include "services/perception/perceiver.h"
#include "tools/in_process_stack.h"

ABSL_FLAG(absl::Duration, duration, absl::Minutes(30), "How long clients keep submitting");
ABSL_FLAG(absl::Duration, report_every, absl::Minutes(1), "Interval between report lines");
ABSL_FLAG(int, robots, 4, "Simulated robots, one client each");
ABSL_FLAG(int64_t, seed, 1, "Seed of the scene and task sequence");
ABSL_FLAG(int, objects, 3, "Objects per random scene (1..10)");
ABSL_FLAG(int, sort_every, 5, "Every Nth task of a client sorts the table (0 = never)");
ABSL_FLAG(int, artifacts_every, 10,
          "Every Nth task of a client is fetched with GetTaskArtifacts (0 = never)");
ABSL_FLAG(int, camera_px, 512, "Observation size (square) the robots capture at");
ABSL_FLAG(int, max_finished_tasks_in_memory, 1000,
          "TaskManagerOptions::max_finished_tasks_in_memory of the coordinator");
ABSL_FLAG(std::string, data_dir, "", "The coordinator's data directory (empty = a fresh one)");
ABSL_FLAG(bool, keep_data, false, "Keep a fresh data directory at the end");

namespace {

using namespace clasp;  // NOLINT

// Process figures from /proc/self.
struct ProcessFigures {
  int64_t rss_kb = 0;
  // What malloc has handed out and not got back (glibc mallinfo2): flat while RSS rises means
  // the allocator holds freed memory (fragmentation, per-thread arenas), not a leak.
  int64_t heap_in_use_kb = 0;
  int threads = 0;
  int open_files = 0;
};

int CountEntries(const char* dir) {
  std::error_code ec;
  int n = 0;
  for (auto it = std::filesystem::directory_iterator(dir, ec);
       !ec && it != std::filesystem::directory_iterator(); it.increment(ec)) {
    ++n;
  }
  return n;
}

ProcessFigures ReadProcess() {
  ProcessFigures f;
  std::ifstream status("/proc/self/status");
  std::string line;
  while (std::getline(status, line)) {
    if (absl::StartsWith(line, "VmRSS:")) f.rss_kb = std::atoll(line.c_str() + 6);
  }
  const struct mallinfo2 heap = mallinfo2();
  f.heap_in_use_kb = static_cast<int64_t>((heap.uordblks + heap.hblkhd) / 1024);
  f.threads = CountEntries("/proc/self/task");
  // Less the descriptor the directory listing itself holds open.
  f.open_files = CountEntries("/proc/self/fd") - 1;
  return f;
}

int64_t FileBytes(const std::string& path) {
  std::error_code ec;
  const auto size = std::filesystem::file_size(path, ec);
  return ec ? 0 : static_cast<int64_t>(size);
}

// Outcomes: the coordinator's verdict (the task's state) against the simulator's ground truth.
struct Outcomes {
  int64_t tasks = 0;
  int64_t success_placed = 0;      // SUCCEEDED, and placed by ground truth
  int64_t failed_not_placed = 0;   // FAILED, and not placed
  int64_t success_not_placed = 0;  // SUCCEEDED, but not placed: a false success
  int64_t failed_placed = 0;       // FAILED, but placed: a false failure
  int64_t errors = 0;              // an RPC failed, or the task ended otherwise
  int64_t sorts = 0;
  int64_t artifacts_fetched = 0;
  double task_seconds = 0.0;                       // summed wall time per task (submission to end)
  std::map<std::string, int64_t> failure_reasons;  // FAILED tasks, by reason
  std::map<std::string, int64_t> error_reasons;    // errors, by status or state and reason
};

class Clients {
 public:
  Clients(std::shared_ptr<grpc::Channel> coordinator, std::shared_ptr<grpc::Channel> simulator)
      : coordinator_(v1::CoordinatorService::NewStub(coordinator)),
        simulator_(v1::SimulatorService::NewStub(simulator)) {}

  // One client: tasks back to back on `robot` until `stop_at`.
  void Run(int robot_index, const std::string& session_id, absl::Time stop_at) {
    std::mt19937_64 rng(static_cast<uint64_t>(absl::GetFlag(FLAGS_seed)) * 1000003u +
                        static_cast<uint64_t>(robot_index));
    const int sort_every = absl::GetFlag(FLAGS_sort_every);
    const int artifacts_every = absl::GetFlag(FLAGS_artifacts_every);
    const int objects = std::clamp(absl::GetFlag(FLAGS_objects), 1, 10);
    for (int64_t n = 1; absl::Now() < stop_at; ++n) {
      // A seeded scene of distinct classes; the first is the pick-and-place target.
      std::vector<int> classes(kNumObjectClasses);
      for (int i = 0; i < kNumObjectClasses; ++i) classes[i] = i + 1;
      std::shuffle(classes.begin(), classes.end(), rng);
      std::vector<std::string> labels;
      for (int i = 0; i < objects; ++i) {
        labels.push_back(ObjectClassName(static_cast<ObjectClass>(classes[i])));
      }
      const bool sort = sort_every > 0 && n % sort_every == 0;
      v1::SubmitTaskRequest request;
      request.set_instruction(sort ? "sort the table"
                                   : absl::StrCat("put the ", labels[0], " in its zone"));
      request.set_max_attempts(3);
      request.set_client_id(absl::StrCat("soak-", robot_index));
      request.mutable_robot()->set_name(absl::StrCat("sim-", robot_index));
      v1::RandomScene* scene = request.mutable_robot()->mutable_sim_random();
      scene->set_seed(static_cast<int64_t>(rng() >> 1));
      for (const std::string& l : labels) scene->add_labels(l);
      RunOne(request, session_id, sort ? std::vector<std::string>() : labels,
             artifacts_every > 0 && n % artifacts_every == 0);
    }
  }

  Outcomes outcomes() const {
    std::lock_guard<std::mutex> lock(mu_);
    return outcomes_;
  }

 private:
  // Runs one task (RunTask, as `clasp run` does), then scores it; `target` empty = a sort.
  void RunOne(const v1::SubmitTaskRequest& request, const std::string& session_id,
              const std::vector<std::string>& target, bool fetch_artifacts) {
    const absl::Time start = absl::Now();
    std::string task_id;
    grpc::Status status;
    {
      grpc::ClientContext ctx;
      ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::minutes(10));
      auto reader = coordinator_->RunTask(&ctx, request);
      v1::TaskEvent e;
      while (reader->Read(&e)) task_id = e.task_id();
      status = reader->Finish();
    }
    v1::Task task;
    if (status.ok() && !task_id.empty()) {
      grpc::ClientContext ctx;
      v1::GetTaskRequest get;
      get.set_task_id(task_id);
      status = coordinator_->GetTask(&ctx, get, &task);
    }
    // Ground truth now: the robot's next task resets its world.
    std::optional<bool> placed;
    std::string ground_truth_error;
    if (status.ok()) placed = GroundTruthPlaced(session_id, target, &ground_truth_error);
    bool fetched = false;
    if (status.ok() && fetch_artifacts) {
      grpc::ClientContext ctx;
      v1::GetTaskArtifactsRequest req;
      req.set_task_id(task_id);
      v1::TaskArtifacts artifacts;
      fetched = coordinator_->GetTaskArtifacts(&ctx, req, &artifacts).ok();
    }

    std::lock_guard<std::mutex> lock(mu_);
    Outcomes& o = outcomes_;
    ++o.tasks;
    o.sorts += target.empty();
    o.artifacts_fetched += fetched;
    o.task_seconds += absl::ToDoubleSeconds(absl::Now() - start);
    const bool succeeded = task.state() == v1::TASK_STATE_SUCCEEDED;
    const bool failed = task.state() == v1::TASK_STATE_FAILED;
    if (!status.ok() || !placed.has_value() || !(succeeded || failed)) {
      ++o.errors;
      ++o.error_reasons[!status.ok() ? absl::StrCat("rpc: ", status.error_message().substr(0, 80))
                        : !placed ? absl::StrCat("ground truth: ", ground_truth_error.substr(0, 80))
                                  : absl::StrCat(v1::TaskState_Name(task.state()), ": ",
                                                 task.reason().substr(0, 80))];
      return;
    }
    if (failed) ++o.failure_reasons[task.reason().substr(0, 80)];
    if (succeeded) {
      ++(*placed ? o.success_placed : o.success_not_placed);
    } else {
      ++(*placed ? o.failed_placed : o.failed_not_placed);
    }
  }

  // The target (or, for a sort, every object) in its category's zone, by the simulator.
  // nullopt (and *error) when the simulator cannot tell, e.g. a world that diverged answers
  // every call FAILED_PRECONDITION until its next Reset.
  std::optional<bool> GroundTruthPlaced(const std::string& session_id,
                                        const std::vector<std::string>& target,
                                        std::string* error) {
    grpc::ClientContext ctx;
    v1::GetGroundTruthRequest req;
    req.set_session_id(session_id);
    v1::GetGroundTruthResponse gt;
    if (grpc::Status s = simulator_->GetGroundTruth(&ctx, req, &gt); !s.ok()) {
      *error = s.error_message();
      return std::nullopt;
    }
    bool all = true;
    int scored = 0;
    for (const v1::ObjectState& o : gt.objects()) {
      if (!target.empty() && o.label() != target.front()) continue;
      grpc::ClientContext sctx;
      v1::ScorePlacementRequest score;
      score.set_session_id(session_id);
      score.set_object_id(o.id());
      v1::ScorePlacementResponse scored_placement;
      if (grpc::Status s = simulator_->ScorePlacement(&sctx, score, &scored_placement); !s.ok()) {
        *error = s.error_message();
        return std::nullopt;
      }
      all = all && scored_placement.in_correct_zone() && !scored_placement.removed();
      ++scored;
    }
    return scored > 0 && all;
  }

  std::unique_ptr<v1::CoordinatorService::Stub> coordinator_;
  std::unique_ptr<v1::SimulatorService::Stub> simulator_;
  mutable std::mutex mu_;
  Outcomes outcomes_;
};

std::string FormatOutcomes(const Outcomes& o) {
  return absl::StrFormat(
      "succeeded&placed %d  failed&not-placed %d  succeeded&NOT-placed %d  failed&placed %d  "
      "errors %d",
      o.success_placed, o.failed_not_placed, o.success_not_placed, o.failed_placed, o.errors);
}

struct Report {
  double elapsed_s;
  Outcomes outcomes;
  ProcessFigures process;
  bool manager_full;  // max_finished_tasks_in_memory reached: the task manager stops growing
};

// One report line: the outcomes so far, the process, the task manager's footprint, and
// ListTasks and GetTask as a client calls them (the first task must stay readable once it has
// left memory), and the store's size on disk.
void PrintReportLine(const Report& r, const clasp::coordinator::TaskManagerFootprint& f,
                     v1::CoordinatorService::Stub& stub, const std::string& data_dir,
                     std::string* first_task) {
  // ListTasks as a client would call it; the oldest task must stay readable once evicted.
  grpc::ClientContext ctx;
  v1::ListTasksResponse listed;
  (void)stub.ListTasks(&ctx, v1::ListTasksRequest(), &listed);
  if (first_task->empty() && listed.tasks_size() > 0) *first_task = listed.tasks(0).task_id();
  bool first_readable = false;
  if (!first_task->empty()) {
    grpc::ClientContext get_ctx;
    v1::GetTaskRequest get;
    get.set_task_id(*first_task);
    v1::Task t;
    first_readable = stub.GetTask(&get_ctx, get, &t).ok();
  }
  const double db_mb =
      (FileBytes(data_dir + "/coordinator.db") + FileBytes(data_dir + "/coordinator.db-wal")) /
      1048576.0;
  std::printf(
      "%7.0f s  tasks %5lld (%5.1f/min)  %s  | RSS %7.1f MB  heap %7.1f MB  threads %3d  fds "
      "%3d | in memory "
      "%4d tasks (%4d finished, %6lld events)  ListTasks %4d  first task readable %s  db %.1f "
      "MB\n",
      r.elapsed_s, static_cast<long long>(r.outcomes.tasks),
      r.outcomes.tasks * 60.0 / std::max(1.0, r.elapsed_s), FormatOutcomes(r.outcomes).c_str(),
      r.process.rss_kb / 1024.0, r.process.heap_in_use_kb / 1024.0, r.process.threads,
      r.process.open_files, f.tasks_in_memory, f.finished_tasks_in_memory,
      static_cast<long long>(f.events_in_memory), listed.tasks_size(),
      first_readable ? "yes" : "no", db_mb);
}

// The most frequent reasons of FAILED tasks and of errors, five of each.
void PrintTopReasons(const Outcomes& o) {
  for (const auto& [what, counts] :
       {std::pair{"failed", &o.failure_reasons}, std::pair{"error", &o.error_reasons}}) {
    std::vector<std::pair<int64_t, std::string>> reasons;
    for (const auto& [reason, count] : *counts) reasons.push_back({count, reason});
    std::sort(reasons.rbegin(), reasons.rend());
    for (size_t i = 0; i < reasons.size() && i < 5; ++i) {
      std::printf("  %s %lld x: %s\n", what, static_cast<long long>(reasons[i].first),
                  reasons[i].second.c_str());
    }
  }
}

// Warm-up (the first report) against the end: outcomes by ground truth, RSS, heap, threads.
void PrintSummary(const std::vector<Report>& reports, int max_finished_tasks_in_memory) {
  const Report& warm = reports.front();
  const Report& last = reports.back();
  const Outcomes& o = last.outcomes;
  const int64_t after_warm = o.tasks - warm.outcomes.tasks;
  std::printf(
      "\nsummary after %.0f s: %lld tasks (%lld sorts), %.2f s mean per task per robot, "
      "%lld artifact fetches\n",
      last.elapsed_s, static_cast<long long>(o.tasks), static_cast<long long>(o.sorts),
      o.task_seconds / std::max<int64_t>(1, o.tasks), static_cast<long long>(o.artifacts_fetched));
  std::printf("outcomes: %s\n", FormatOutcomes(o).c_str());
  const int64_t judged =
      o.success_placed + o.failed_not_placed + o.success_not_placed + o.failed_placed;
  const int64_t placed = o.success_placed + o.failed_placed;      // by ground truth
  const int64_t agreed = o.success_placed + o.failed_not_placed;  // verdict = ground truth
  std::printf(
      "ground truth placed %lld / %lld (%.1f %%); coordinator verdict agrees with it in "
      "%lld / %lld (%.1f %%)\n",
      static_cast<long long>(placed), static_cast<long long>(judged),
      100.0 * placed / std::max<int64_t>(1, judged), static_cast<long long>(agreed),
      static_cast<long long>(judged), 100.0 * agreed / std::max<int64_t>(1, judged));
  std::printf(
      "RSS %.1f MB at warm-up (%.0f s, %lld tasks) -> %.1f MB at the end: %+.1f MB, "
      "%+.2f KB per task after warm-up\n",
      warm.process.rss_kb / 1024.0, warm.elapsed_s, static_cast<long long>(warm.outcomes.tasks),
      last.process.rss_kb / 1024.0, (last.process.rss_kb - warm.process.rss_kb) / 1024.0,
      after_warm > 0 ? static_cast<double>(last.process.rss_kb - warm.process.rss_kb) / after_warm
                     : 0.0);
  // From the first report with the task manager full: what grows after that is not tasks.
  const auto full =
      std::find_if(reports.begin(), reports.end(), [](const Report& r) { return r.manager_full; });
  if (full != reports.end() && full->outcomes.tasks < o.tasks) {
    std::printf(
        "RSS %.1f MB once %d finished tasks were in memory (%.0f s, %lld tasks) -> %.1f "
        "MB: %+.2f KB per task since\n",
        full->process.rss_kb / 1024.0, max_finished_tasks_in_memory, full->elapsed_s,
        static_cast<long long>(full->outcomes.tasks), last.process.rss_kb / 1024.0,
        static_cast<double>(last.process.rss_kb - full->process.rss_kb) /
            static_cast<double>(o.tasks - full->outcomes.tasks));
  }
  std::printf("heap in use %.1f MB -> %.1f MB: %+.2f KB per task after warm-up\n",
              warm.process.heap_in_use_kb / 1024.0, last.process.heap_in_use_kb / 1024.0,
              after_warm > 0
                  ? static_cast<double>(last.process.heap_in_use_kb - warm.process.heap_in_use_kb) /
                        after_warm
                  : 0.0);
  std::printf("threads %d -> %d, open files %d -> %d\n", warm.process.threads, last.process.threads,
              warm.process.open_files, last.process.open_files);
  PrintTopReasons(o);
}

// A report every report_every from start until stop_at; the last one once the client
// threads (joined here) are done.
std::vector<Report> ReportUntil(absl::Time start, absl::Time stop_at, absl::Duration report_every,
                                std::vector<std::thread>& threads, const Clients& clients,
                                const clasp::coordinator::TaskManager& manager,
                                int max_finished_tasks_in_memory,
                                v1::CoordinatorService::Stub& stub, const std::string& data_dir) {
  std::vector<Report> reports;
  std::string first_task;
  bool done = false;
  while (!done) {
    absl::Time next = start + report_every * static_cast<double>(reports.size() + 1);
    if (next >= stop_at) {
      next = stop_at;
      done = true;
    }
    absl::SleepFor(next - absl::Now());
    // The process figures while the clients still run (the last tasks in flight), then the
    // outcomes once they are done.
    const ProcessFigures process = ReadProcess();
    const clasp::coordinator::TaskManagerFootprint f = manager.Footprint();
    if (done) {
      for (std::thread& t : threads) t.join();
    }
    Report r{absl::ToDoubleSeconds(absl::Now() - start), clients.outcomes(), process,
             f.finished_tasks_in_memory >= max_finished_tasks_in_memory};
    PrintReportLine(r, f, stub, data_dir, &first_task);
    std::fflush(stdout);
    reports.push_back(std::move(r));
  }

  return reports;
}

// The stack with the classifier model found as clasp-stack finds it (data_files.h).
absl::StatusOr<std::unique_ptr<clasp::InProcessStack>> StartStack() {
  ASSIGN_OR_RETURN(const std::string model, clasp::FindDataFile(CLASP_PERCEPTION_MODEL_NAME));
  clasp::InProcessStackOptions options;
  ASSIGN_OR_RETURN(options.perceiver, clasp::perception::Perceiver::FromModelFile(model));
  return clasp::InProcessStack::Start(std::move(options));
}

// The robots (one simulator session each; the clients need the session ids for ground
// truth, hence not BuildSimTaskManager) and the coordinator's task manager with an artifact
// store under options.data_dir, set on the stack's coordinator.
absl::StatusOr<std::unique_ptr<clasp::coordinator::TaskManager>> StartRobots(
    clasp::InProcessStack& stack, int robots, clasp::coordinator::TaskManagerOptions options,
    std::vector<std::string>* sessions) {
  const std::shared_ptr<grpc::Channel>& self = stack.channel();
  const clasp::coordinator::ServiceChannels channels{self, self, self, self, self};
  const int camera_px = absl::GetFlag(FLAGS_camera_px);
  std::vector<clasp::coordinator::RobotStages> stages;
  for (int i = 0; i < robots; ++i) {
    ASSIGN_OR_RETURN(const clasp::coordinator::SimSession session,
                     clasp::coordinator::SimScenePreparer::CreateSession(self, camera_px));
    sessions->push_back(session.id);
    stages.push_back(
        clasp::coordinator::SimRobotStages(absl::StrCat("sim-", i), session, channels, camera_px));
  }
  ASSIGN_OR_RETURN(std::unique_ptr<clasp::coordinator::ArtifactStore> store,
                   clasp::coordinator::ArtifactStore::Open(options.data_dir + "/artifacts"));
  std::shared_ptr<clasp::coordinator::ArtifactStore> artifacts = std::move(store);
  stack.coordinator().SetArtifacts(artifacts.get());
  options.artifacts = artifacts;
  ASSIGN_OR_RETURN(std::unique_ptr<clasp::coordinator::TaskManager> manager,
                   clasp::coordinator::TaskManager::Create(options, std::move(stages)));
  stack.coordinator().SetManager(manager.get());
  return manager;
}

}  // namespace

int main(int argc, char** argv) {
  clasp::InitBinary(argc, argv, "coordinator_soak",
                    "coordinator_soak: the whole stack in one process under continuous tasks\n"
                    "Usage: coordinator_soak [--duration=30m] [--report_every=1m] [--robots=4]");
  const absl::Duration duration = absl::GetFlag(FLAGS_duration);
  const absl::Duration report_every = absl::GetFlag(FLAGS_report_every);
  const int robots = absl::GetFlag(FLAGS_robots);
  if (robots < 1 || report_every <= absl::ZeroDuration()) {
    std::fprintf(stderr, "error: --robots must be >= 1 and --report_every > 0\n");
    return 2;
  }
  std::string data_dir = absl::GetFlag(FLAGS_data_dir);
  const bool fresh = data_dir.empty();
  if (fresh) {
    data_dir =
        absl::StrCat(std::filesystem::temp_directory_path().string(), "/clasp-soak-", getpid());
    std::filesystem::remove_all(data_dir);
  }

  // The services, as clasp-stack has them (the installed or staged classifier model).
  absl::StatusOr<std::unique_ptr<clasp::InProcessStack>> stack = StartStack();
  if (!stack.ok()) {
    std::fprintf(stderr, "error: %s\n", std::string(stack.status().message()).c_str());
    return 1;
  }
  clasp::GrpcServer& server = (*stack)->server();

  std::vector<std::string> sessions;
  clasp::coordinator::TaskManagerOptions options;
  options.data_dir = data_dir;
  options.max_finished_tasks_in_memory = absl::GetFlag(FLAGS_max_finished_tasks_in_memory);
  absl::StatusOr<std::unique_ptr<clasp::coordinator::TaskManager>> manager =
      StartRobots(**stack, robots, options, &sessions);
  if (!manager.ok()) {
    std::fprintf(stderr, "error: %s\n", manager.status().ToString().c_str());
    return 1;
  }
  const int camera_px = absl::GetFlag(FLAGS_camera_px);

  // Clients over TCP, as remote clients would be.
  const std::shared_ptr<grpc::Channel> tcp = clasp::MakeChannel(server.address());
  Clients clients(tcp, tcp);
  auto list_stub = v1::CoordinatorService::NewStub(tcp);
  std::printf(
      "soak: %d robots, %s, report every %s, seed %lld, %d objects, sort every %d, "
      "camera %d px, max_finished_tasks_in_memory %d, data %s\n",
      robots, absl::FormatDuration(duration).c_str(), absl::FormatDuration(report_every).c_str(),
      static_cast<long long>(absl::GetFlag(FLAGS_seed)), absl::GetFlag(FLAGS_objects),
      absl::GetFlag(FLAGS_sort_every), camera_px, options.max_finished_tasks_in_memory,
      data_dir.c_str());
  const ProcessFigures at_start = ReadProcess();
  std::printf("start: RSS %.1f MB, threads %d, open files %d\n", at_start.rss_kb / 1024.0,
              at_start.threads, at_start.open_files);
  std::fflush(stdout);

  const absl::Time start = absl::Now();
  const absl::Time stop_at = start + duration;
  std::vector<std::thread> threads;
  for (int i = 0; i < robots; ++i) {
    threads.emplace_back([&, i] { clients.Run(i, sessions[i], stop_at); });
  }
  const std::vector<Report> reports =
      ReportUntil(start, stop_at, report_every, threads, clients, **manager,
                  options.max_finished_tasks_in_memory, *list_stub, data_dir);
  PrintSummary(reports, options.max_finished_tasks_in_memory);
  std::fflush(stdout);

  (*manager)->Shutdown();
  server.Shutdown();
  manager->reset();
  if (fresh && !absl::GetFlag(FLAGS_keep_data)) std::filesystem::remove_all(data_dir);
  return 0;
}
