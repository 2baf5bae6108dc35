// Every CoordinatorService RPC against a generated table of bad inputs (empty, NaN and
// infinities, unknown enum values, 10 MB strings, overlong and unknown ids) over a real
// localhost server: each answers INVALID_ARGUMENT or NOT_FOUND naming the field, never
// UNKNOWN, with a short message (a client string is quoted by a prefix at most), within 1 s,
// and stores nothing.

#include <unistd.h>

#include <cmath>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <limits>
#include <memory>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "clasp/v1/coordinator.grpc.pb.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "services/common/grpc/server.h"
#include "services/coordinator/grpc/coordinator_service.h"
#include "services/coordinator/task_manager.h"
#include "tests/coordinator/fake_stages.h"
#include "tests/status_matchers.h"
#include "tests/test_server_options.h"

namespace clasp::coordinator {
namespace {

using ::clasp::testing::IsOk;
using ::testing::HasSubstr;

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kInf = std::numeric_limits<double>::infinity();
const std::string& Huge() {
  static const std::string* const s = new std::string(10 << 20, 'a');  // 10 MiB
  return *s;
}

// One bad request: the RPC it goes to, how to make the call, the code and the field the
// message must name.
struct BadInput {
  std::string rpc;
  std::string what;
  std::function<grpc::Status(v1::CoordinatorService::Stub&, grpc::ClientContext*)> call;
  grpc::StatusCode code = grpc::StatusCode::INVALID_ARGUMENT;
  std::string field;
};

v1::SubmitTaskRequest ValidSubmit() {
  v1::SubmitTaskRequest r;
  r.set_instruction("put the hammer in the tools zone");
  r.mutable_robot()->set_name("sim-0");
  r.set_client_id("bad-input-test");
  return r;
}

// Bad variants of a valid SubmitTaskRequest, each naming the field it breaks.
struct SubmitMutation {
  std::string what;
  std::string field;
  std::function<void(v1::SubmitTaskRequest&)> mutate;
};

std::vector<SubmitMutation> SubmitMutations() {
  std::vector<SubmitMutation> m;
  const auto add = [&](std::string what, std::string field,
                       std::function<void(v1::SubmitTaskRequest&)> f) {
    m.push_back({std::move(what), std::move(field), std::move(f)});
  };
  // Strings: empty, just over the bound, 10 MiB.
  add("empty instruction", "instruction", [](auto& r) { r.clear_instruction(); });
  add("501-byte instruction", "instruction",
      [](auto& r) { r.set_instruction(std::string(501, 'x')); });
  add("10 MiB instruction", "instruction", [](auto& r) { r.set_instruction(Huge()); });
  for (const auto& [field, setter] :
       std::vector<std::pair<std::string, std::function<void(v1::SubmitTaskRequest&,
                                                             const std::string&)>>>{
           {"client_id", [](auto& r, const std::string& s) { r.set_client_id(s); }},
           {"idempotency_key", [](auto& r, const std::string& s) { r.set_idempotency_key(s); }},
           {"robot.name", [](auto& r, const std::string& s) { r.mutable_robot()->set_name(s); }},
       }) {
    add("129-byte " + field, field, [setter = setter](auto& r) { setter(r, std::string(129, 'k')); });
    add("10 MiB " + field, field, [setter = setter](auto& r) { setter(r, Huge()); });
  }
  add("unknown robot", "robot", [](auto& r) { r.mutable_robot()->set_name("sim-9"); });
  // Integers out of range.
  for (const int32_t v : {0, -1, 11, std::numeric_limits<int32_t>::min(),
                          std::numeric_limits<int32_t>::max()}) {
    add(absl::StrCat("max_attempts ", v), "max_attempts", [v](auto& r) { r.set_max_attempts(v); });
  }
  // Unknown enum values.
  for (const int v : {3, 99, -1, std::numeric_limits<int32_t>::max()}) {
    add(absl::StrCat("policy ", v), "policy",
        [v](auto& r) { r.set_policy(static_cast<v1::Policy>(v)); });
  }
  // Durations: negative, malformed, absurdly long.
  const auto deadline = [&](int64_t s, int32_t ns, const std::string& field) {
    add(absl::StrCat("deadline ", s, " s ", ns, " ns"), field, [s, ns](auto& r) {
      r.mutable_deadline()->set_seconds(s);
      r.mutable_deadline()->set_nanos(ns);
    });
  };
  deadline(-1, 0, "deadline");
  deadline(0, -1, "deadline");
  deadline(0, 1'000'000'000, "deadline.nanos");
  deadline(604'801, 0, "deadline");
  deadline(std::numeric_limits<int64_t>::max(), 0, "deadline");
  deadline(std::numeric_limits<int64_t>::min(), 0, "deadline");
  // The simulated scene: counts, class names, non-finite numbers.
  for (const int32_t v : {-1, 11, std::numeric_limits<int32_t>::min(),
                          std::numeric_limits<int32_t>::max()}) {
    add(absl::StrCat("sim_random.num_objects ", v), "robot.sim_random.num_objects",
        [v](auto& r) { r.mutable_robot()->mutable_sim_random()->set_num_objects(v); });
  }
  for (const std::string& label : {std::string("unicorn"), std::string(), Huge()}) {
    add(absl::StrCat(label.size(), "-byte sim_random label"), "robot.sim_random.labels[0]",
        [label](auto& r) { r.mutable_robot()->mutable_sim_random()->add_labels(label); });
    add(absl::StrCat(label.size(), "-byte sim_spec label"), "robot.sim_spec.objects[0].label",
        [label](auto& r) { r.mutable_robot()->mutable_sim_spec()->add_objects()->set_label(label); });
  }
  add("16 sim_random labels", "robot.sim_random.labels", [](auto& r) {
    for (int i = 0; i < 16; ++i) r.mutable_robot()->mutable_sim_random()->add_labels("hammer");
  });
  add("11 sim_spec objects", "robot.sim_spec.objects", [](auto& r) {
    for (int i = 0; i < 11; ++i) {
      v1::ObjectPlacement* o = r.mutable_robot()->mutable_sim_spec()->add_objects();
      o->set_label("hammer");
      o->set_x_m(0.3);
      o->set_y_m(-0.1 + 0.01 * i);
    }
  });
  using Setter = void (v1::ObjectPlacement::*)(double);
  for (const auto& [name, setter] : std::vector<std::pair<std::string, Setter>>{
           {"x_m", &v1::ObjectPlacement::set_x_m},
           {"y_m", &v1::ObjectPlacement::set_y_m},
           {"yaw_rad", &v1::ObjectPlacement::set_yaw_rad}}) {
    for (const double v : {kNaN, kInf, -kInf}) {
      // The bad number on the third object: the message names its index.
      add(absl::StrCat("sim_spec objects[2].", name, " ", v),
          absl::StrCat("robot.sim_spec.objects[2].", name), [name = name, setter = setter, v](auto& r) {
            for (int i = 0; i < 3; ++i) {
              v1::ObjectPlacement* o = r.mutable_robot()->mutable_sim_spec()->add_objects();
              o->set_label("hammer");
              o->set_x_m(0.3);
              o->set_y_m(-0.1 + 0.05 * i);
              if (i == 2) (o->*setter)(v);
            }
          });
    }
  }
  return m;
}

grpc::Status ReadAll(grpc::ClientReader<v1::TaskEvent>& reader, int* events) {
  v1::TaskEvent e;
  while (reader.Read(&e)) ++*events;
  return reader.Finish();
}

// The whole table, for a server that knows `existing` (a finished task).
std::vector<BadInput> Table(const std::string& existing) {
  std::vector<BadInput> table;
  for (const SubmitMutation& m : SubmitMutations()) {
    v1::SubmitTaskRequest request = ValidSubmit();
    m.mutate(request);
    table.push_back({"SubmitTask", m.what,
                     [request](v1::CoordinatorService::Stub& stub, grpc::ClientContext* ctx) {
                       v1::SubmitTaskResponse response;
                       return stub.SubmitTask(ctx, request, &response);
                     },
                     grpc::StatusCode::INVALID_ARGUMENT, m.field});
    table.push_back({"RunTask", m.what,
                     [request](v1::CoordinatorService::Stub& stub, grpc::ClientContext* ctx) {
                       int events = 0;
                       grpc::Status s = ReadAll(*stub.RunTask(ctx, request), &events);
                       // A refused task streams nothing.
                       if (events != 0) return grpc::Status(grpc::StatusCode::OK, "streamed");
                       return s;
                     },
                     grpc::StatusCode::INVALID_ARGUMENT, m.field});
  }

  // Task ids: malformed ones are INVALID_ARGUMENT, well-formed unknown ones NOT_FOUND.
  const std::vector<std::pair<std::string, grpc::StatusCode>> ids = {
      {"", grpc::StatusCode::INVALID_ARGUMENT},
      {Huge(), grpc::StatusCode::INVALID_ARGUMENT},
      {std::string(65, 'a'), grpc::StatusCode::INVALID_ARGUMENT},
      {"../../etc/passwd", grpc::StatusCode::INVALID_ARGUMENT},
      {"task-\x01\x7f", grpc::StatusCode::INVALID_ARGUMENT},
      {"task-\xc3\xa9", grpc::StatusCode::INVALID_ARGUMENT},  // "task-é"
      {"task 1; DROP TABLE tasks", grpc::StatusCode::INVALID_ARGUMENT},
      {"task-00000000deadbeef", grpc::StatusCode::NOT_FOUND},
      {"99999999999999999999999999999999999999999999", grpc::StatusCode::NOT_FOUND},
      {std::string(64, 'z'), grpc::StatusCode::NOT_FOUND},
  };
  for (const auto& [id, code] : ids) {
    const std::string what = absl::StrCat(id.size(), "-byte task_id '", id.substr(0, 16), "'");
    table.push_back({"WatchTask", what,
                     [id = id](v1::CoordinatorService::Stub& stub, grpc::ClientContext* ctx) {
                       v1::WatchTaskRequest r;
                       r.set_task_id(id);
                       int events = 0;
                       return ReadAll(*stub.WatchTask(ctx, r), &events);
                     },
                     code, "task_id"});
    table.push_back({"GetTask", what,
                     [id = id](v1::CoordinatorService::Stub& stub, grpc::ClientContext* ctx) {
                       v1::GetTaskRequest r;
                       r.set_task_id(id);
                       v1::Task t;
                       return stub.GetTask(ctx, r, &t);
                     },
                     code, "task_id"});
    table.push_back({"CancelTask", what,
                     [id = id](v1::CoordinatorService::Stub& stub, grpc::ClientContext* ctx) {
                       v1::CancelTaskRequest r;
                       r.set_task_id(id);
                       v1::Task t;
                       return stub.CancelTask(ctx, r, &t);
                     },
                     code, "task_id"});
    table.push_back({"GetTaskArtifacts", what,
                     [id = id](v1::CoordinatorService::Stub& stub, grpc::ClientContext* ctx) {
                       v1::GetTaskArtifactsRequest r;
                       r.set_task_id(id);
                       v1::TaskArtifacts a;
                       return stub.GetTaskArtifacts(ctx, r, &a);
                     },
                     code, "task_id"});
  }
  for (const int64_t from : {int64_t{-1}, std::numeric_limits<int64_t>::min()}) {
    table.push_back({"WatchTask", absl::StrCat("from_sequence ", from),
                     [existing, from](v1::CoordinatorService::Stub& stub,
                                      grpc::ClientContext* ctx) {
                       v1::WatchTaskRequest r;
                       r.set_task_id(existing);
                       r.set_from_sequence(from);
                       int events = 0;
                       return ReadAll(*stub.WatchTask(ctx, r), &events);
                     },
                     grpc::StatusCode::INVALID_ARGUMENT, "from_sequence"});
  }

  for (const int v : {6, 99, -1, std::numeric_limits<int32_t>::min()}) {
    table.push_back({"ListTasks", absl::StrCat("state ", v),
                     [v](v1::CoordinatorService::Stub& stub, grpc::ClientContext* ctx) {
                       v1::ListTasksRequest r;
                       r.set_state(static_cast<v1::TaskState>(v));
                       v1::ListTasksResponse out;
                       return stub.ListTasks(ctx, r, &out);
                     },
                     grpc::StatusCode::INVALID_ARGUMENT, "state"});
  }
  for (const int32_t v : {-1, std::numeric_limits<int32_t>::min()}) {
    table.push_back({"ListTasks", absl::StrCat("page_size ", v),
                     [v](v1::CoordinatorService::Stub& stub, grpc::ClientContext* ctx) {
                       v1::ListTasksRequest r;
                       r.set_page_size(v);
                       v1::ListTasksResponse out;
                       return stub.ListTasks(ctx, r, &out);
                     },
                     grpc::StatusCode::INVALID_ARGUMENT, "page_size"});
  }
  return table;
}

TEST(CoordinatorBadInput, EveryRpcRefusesEveryBadInputNamingTheField) {
  const std::string dir = absl::StrCat(::testing::TempDir(), "/coord_bad_input_", getpid(), "_",
                                       absl::ToUnixNanos(absl::Now()));
  std::filesystem::remove_all(dir);
  fakes::FakeObject hammer;
  hammer.id = 1;
  hammer.object_class = ObjectClass::kHammer;
  hammer.p_B = Eigen::Vector2d(0.30, -0.10);
  auto world = std::make_shared<fakes::FakeWorld>(std::vector<fakes::FakeObject>{hammer},
                                                  fakes::DefaultZones(), fakes::FakeLatencies{});
  TaskManagerOptions options;
  options.data_dir = dir;
  std::vector<RobotStages> robots;
  robots.push_back(world->MakeStages("sim-0"));
  absl::StatusOr<std::unique_ptr<TaskManager>> manager =
      TaskManager::Create(options, std::move(robots));
  ASSERT_THAT(manager, IsOk());
  CoordinatorServiceImpl service(absl::Minutes(1));
  service.SetManager(manager->get());
  GrpcServer server(clasp::testing::TestServerOptions());
  server.AddService(&service, "clasp.v1.CoordinatorService");
  ASSERT_THAT(server.Start(), IsOk());
  auto stub = v1::CoordinatorService::NewStub(MakeChannel(server.address()));

  // The valid request the table's submissions are variants of: accepted and run.
  std::string existing;
  {
    grpc::ClientContext ctx;
    v1::SubmitTaskResponse response;
    const grpc::Status s = stub->SubmitTask(&ctx, ValidSubmit(), &response);
    ASSERT_TRUE(s.ok()) << s.error_message();
    existing = response.task_id();
    ASSERT_THAT((*manager)->WaitUntilDone(existing, absl::Seconds(10)), IsOk());
  }

  const std::vector<BadInput> table = Table(existing);
  int refused = 0;
  double slowest_s = 0;
  for (const BadInput& c : table) {
    SCOPED_TRACE(c.rpc + ": " + c.what);
    grpc::ClientContext ctx;
    ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(5));
    const absl::Time start = absl::Now();
    const grpc::Status s = c.call(*stub, &ctx);
    const double elapsed_s = absl::ToDoubleSeconds(absl::Now() - start);
    slowest_s = std::max(slowest_s, elapsed_s);
    EXPECT_EQ(s.error_code(), c.code) << s.error_message();
    EXPECT_NE(s.error_code(), grpc::StatusCode::UNKNOWN);
    EXPECT_THAT(s.error_message(), HasSubstr(c.field));
    // A client string is quoted by a 32-byte prefix at most.
    EXPECT_LE(s.error_message().size(), 200u) << s.error_message();
    EXPECT_LT(elapsed_s, 1.0);
    refused += s.error_code() == c.code && s.error_message().find(c.field) != std::string::npos;
  }
  std::printf("%d of %zu bad inputs refused with the right code naming the field; slowest %.3f s\n",
              refused, table.size(), slowest_s);
  EXPECT_EQ(refused, static_cast<int>(table.size()));

  // Nothing was stored: the one valid task is the only one, untouched.
  const std::vector<TaskRecord> tasks = (*manager)->List();
  ASSERT_EQ(tasks.size(), 1u);
  EXPECT_EQ(tasks[0].id, existing);
  EXPECT_EQ(tasks[0].state, TaskState::kSucceeded);
  EXPECT_EQ(tasks[0].spec.client_id, "bad-input-test");

  server.Shutdown();
  (*manager)->Shutdown();
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace clasp::coordinator
