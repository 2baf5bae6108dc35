#include "services/coordinator/task_store.h"

#include <sqlite3.h>

#include <algorithm>
#include <filesystem>
#include <system_error>

#include "absl/strings/escaping.h"
#include "absl/strings/str_cat.h"
#include "services/common/status_macros.h"

namespace clasp::coordinator {

namespace {

int64_t ToMicros(absl::Time t) {
  if (t == absl::InfinitePast()) return INT64_MIN;
  if (t == absl::InfiniteFuture()) return INT64_MAX;
  return absl::ToUnixMicros(t);
}
absl::Time FromMicros(int64_t us) {
  if (us == INT64_MIN) return absl::InfinitePast();
  if (us == INT64_MAX) return absl::InfiniteFuture();
  return absl::FromUnixMicros(us);
}

absl::Status SqliteError(sqlite3* db, const char* what) {
  const int code = sqlite3_extended_errcode(db);
  const std::string msg = absl::StrCat("sqlite ", what, ": ", sqlite3_errmsg(db));
  if ((code & 0xff) == SQLITE_CONSTRAINT) return absl::AlreadyExistsError(msg);
  if ((code & 0xff) == SQLITE_BUSY || (code & 0xff) == SQLITE_LOCKED) {
    return absl::UnavailableError(msg);
  }
  return absl::InternalError(msg);
}

// A prepared statement that finalizes itself.
class Statement {
 public:
  Statement(sqlite3* db, const char* sql) : db_(db) {
    ok_ = sqlite3_prepare_v2(db, sql, -1, &stmt_, nullptr) == SQLITE_OK;
  }
  ~Statement() { sqlite3_finalize(stmt_); }
  bool ok() const { return ok_; }
  sqlite3_stmt* get() { return stmt_; }
  void Bind(int i, const std::string& s) {
    sqlite3_bind_text(stmt_, i, s.data(), static_cast<int>(s.size()), SQLITE_TRANSIENT);
  }
  void Bind(int i, int64_t v) { sqlite3_bind_int64(stmt_, i, v); }
  std::string Text(int col) {
    const unsigned char* t = sqlite3_column_text(stmt_, col);
    return t ? reinterpret_cast<const char*>(t) : "";
  }
  int64_t Int(int col) { return sqlite3_column_int64(stmt_, col); }

 private:
  sqlite3* db_;
  sqlite3_stmt* stmt_ = nullptr;
  bool ok_ = false;
};

constexpr const char* kSchema = R"sql(
CREATE TABLE IF NOT EXISTS tasks (
  id TEXT PRIMARY KEY,
  submit_order INTEGER NOT NULL,
  instruction TEXT NOT NULL,
  max_attempts INTEGER NOT NULL,
  policy INTEGER NOT NULL,
  robot TEXT NOT NULL,
  client_id TEXT NOT NULL,
  idempotency_key TEXT NOT NULL,
  deadline_us INTEGER NOT NULL,
  state INTEGER NOT NULL,
  reason TEXT NOT NULL,
  created_us INTEGER NOT NULL,
  started_us INTEGER NOT NULL,
  finished_us INTEGER NOT NULL,
  objects_placed INTEGER NOT NULL,
  objects_total INTEGER NOT NULL,
  attempts INTEGER NOT NULL,
  setup_b64 TEXT NOT NULL DEFAULT '');
CREATE UNIQUE INDEX IF NOT EXISTS tasks_idempotency
  ON tasks(client_id, idempotency_key) WHERE idempotency_key != '';
-- ListTasks reads the newest tasks (all, or in one state) without scanning the table.
CREATE INDEX IF NOT EXISTS tasks_submit_order ON tasks(submit_order);
CREATE INDEX IF NOT EXISTS tasks_state_submit_order ON tasks(state, submit_order);
CREATE TABLE IF NOT EXISTS events (
  task_id TEXT NOT NULL,
  sequence INTEGER NOT NULL,
  json TEXT NOT NULL,
  PRIMARY KEY (task_id, sequence));
)sql";

// Every TaskRecord column, then the highest stored event sequence (the record's last_sequence:
// the events' primary key makes it one index lookup per row) and the setup.
constexpr const char* kTaskColumns =
    "SELECT id, submit_order, instruction, max_attempts, policy, robot, client_id, "
    "idempotency_key, deadline_us, state, reason, created_us, started_us, finished_us, "
    "objects_placed, objects_total, attempts, "
    "(SELECT COALESCE(MAX(sequence), 0) FROM events WHERE events.task_id = tasks.id), "
    "setup_b64";

}  // namespace

absl::StatusOr<std::unique_ptr<TaskStore>> TaskStore::Open(const std::string& data_dir) {
  if (data_dir.empty()) return absl::InvalidArgumentError("data_dir is empty");
  std::error_code ec;
  std::filesystem::create_directories(data_dir, ec);
  if (ec) {
    return absl::InternalError(
        absl::StrCat("data_dir '", data_dir, "' cannot be created: ", ec.message()));
  }
  const std::string path = (std::filesystem::path(data_dir) / "coordinator.db").string();
  sqlite3* db = nullptr;
  if (sqlite3_open_v2(path.c_str(), &db,
                      SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE | SQLITE_OPEN_FULLMUTEX,
                      nullptr) != SQLITE_OK) {
    absl::Status s = absl::InternalError(
        absl::StrCat("sqlite open '", path, "': ", db ? sqlite3_errmsg(db) : "out of memory"));
    sqlite3_close(db);
    return s;
  }
  sqlite3_busy_timeout(db, 5000);
  std::unique_ptr<TaskStore> store(new TaskStore(db, path));
  // WAL: readers never block the writer; NORMAL sync is durable across process crashes.
  if (absl::Status s = store->Exec("PRAGMA journal_mode=WAL;"); !s.ok()) return s;
  if (absl::Status s = store->Exec("PRAGMA synchronous=NORMAL;"); !s.ok()) return s;
  if (absl::Status s = store->Exec(kSchema); !s.ok()) return s;
  return store;
}

TaskStore::~TaskStore() { sqlite3_close(db_); }

absl::Status TaskStore::Exec(const char* sql) const {
  char* err = nullptr;
  if (sqlite3_exec(db_, sql, nullptr, nullptr, &err) != SQLITE_OK) {
    absl::Status s = absl::InternalError(absl::StrCat("sqlite exec: ", err ? err : "?"));
    sqlite3_free(err);
    return s;
  }
  return absl::OkStatus();
}

absl::Status TaskStore::Insert(const TaskRecord& r) {
  std::lock_guard<std::mutex> lock(mu_);
  Statement st(db_,
               "INSERT INTO tasks (id, submit_order, instruction, max_attempts, policy, robot, "
               "client_id, idempotency_key, deadline_us, state, reason, created_us, started_us, "
               "finished_us, objects_placed, objects_total, attempts, setup_b64) VALUES "
               "(?1,?2,?3,?4,?5,?6,?7,?8,?9,?10,?11,?12,?13,?14,?15,?16,?17,?18)");
  if (!st.ok()) return SqliteError(db_, "prepare insert");
  st.Bind(1, r.id);
  st.Bind(2, r.submit_order);
  st.Bind(3, r.spec.instruction);
  st.Bind(4, static_cast<int64_t>(r.spec.max_attempts));
  st.Bind(5, static_cast<int64_t>(r.spec.policy));
  st.Bind(6, r.spec.robot);
  st.Bind(7, r.spec.client_id);
  st.Bind(8, r.spec.idempotency_key);
  st.Bind(9, ToMicros(r.spec.deadline));
  st.Bind(10, static_cast<int64_t>(r.state));
  st.Bind(11, r.reason);
  st.Bind(12, ToMicros(r.created));
  st.Bind(13, ToMicros(r.started));
  st.Bind(14, ToMicros(r.finished));
  st.Bind(15, static_cast<int64_t>(r.objects_placed));
  st.Bind(16, static_cast<int64_t>(r.objects_total));
  st.Bind(17, static_cast<int64_t>(r.attempts));
  // Base64: the setup is binary and this column is TEXT.
  st.Bind(18, absl::Base64Escape(r.spec.setup));
  if (sqlite3_step(st.get()) != SQLITE_DONE) return SqliteError(db_, "insert task");
  return absl::OkStatus();
}

absl::Status TaskStore::Update(const TaskRecord& r) {
  std::lock_guard<std::mutex> lock(mu_);
  Statement st(db_,
               "UPDATE tasks SET state=?2, reason=?3, started_us=?4, finished_us=?5, "
               "objects_placed=?6, objects_total=?7, attempts=?8 WHERE id=?1");
  if (!st.ok()) return SqliteError(db_, "prepare update");
  st.Bind(1, r.id);
  st.Bind(2, static_cast<int64_t>(r.state));
  st.Bind(3, r.reason);
  st.Bind(4, ToMicros(r.started));
  st.Bind(5, ToMicros(r.finished));
  st.Bind(6, static_cast<int64_t>(r.objects_placed));
  st.Bind(7, static_cast<int64_t>(r.objects_total));
  st.Bind(8, static_cast<int64_t>(r.attempts));
  if (sqlite3_step(st.get()) != SQLITE_DONE) return SqliteError(db_, "update task");
  if (sqlite3_changes(db_) == 0) return absl::NotFoundError(absl::StrCat("task_id '", r.id, "'"));
  return absl::OkStatus();
}

absl::Status TaskStore::AppendEvent(const TaskEvent& e) {
  std::lock_guard<std::mutex> lock(mu_);
  Statement st(db_, "INSERT INTO events (task_id, sequence, json) VALUES (?1, ?2, ?3)");
  if (!st.ok()) return SqliteError(db_, "prepare event");
  st.Bind(1, e.task_id);
  st.Bind(2, e.sequence);
  st.Bind(3, TaskEventToJson(e));
  if (sqlite3_step(st.get()) != SQLITE_DONE) return SqliteError(db_, "insert event");
  return absl::OkStatus();
}

absl::StatusOr<std::vector<TaskRecord>> TaskStore::SelectTasksLocked(
    const std::string& sql, const std::function<void(sqlite3_stmt*)>& bind) const {
  const std::string query = absl::StrCat(kTaskColumns, " ", sql);
  Statement st(db_, query.c_str());
  if (!st.ok()) return SqliteError(db_, "prepare load");
  bind(st.get());
  std::vector<TaskRecord> out;
  int rc;
  while ((rc = sqlite3_step(st.get())) == SQLITE_ROW) {
    TaskRecord r;
    r.id = st.Text(0);
    r.submit_order = st.Int(1);
    r.spec.instruction = st.Text(2);
    r.spec.max_attempts = static_cast<int>(st.Int(3));
    r.spec.policy = static_cast<Policy>(st.Int(4));
    r.spec.robot = st.Text(5);
    r.spec.client_id = st.Text(6);
    r.spec.idempotency_key = st.Text(7);
    r.spec.deadline = FromMicros(st.Int(8));
    r.state = static_cast<TaskState>(st.Int(9));
    r.reason = st.Text(10);
    r.created = FromMicros(st.Int(11));
    r.started = FromMicros(st.Int(12));
    r.finished = FromMicros(st.Int(13));
    r.objects_placed = static_cast<int>(st.Int(14));
    r.objects_total = static_cast<int>(st.Int(15));
    r.attempts = static_cast<int>(st.Int(16));
    r.last_sequence = st.Int(17);
    if (!absl::Base64Unescape(st.Text(18), &r.spec.setup)) {
      return absl::InternalError(absl::StrCat("stored task '", r.id, "': corrupt setup"));
    }
    out.push_back(std::move(r));
  }
  if (rc != SQLITE_DONE) return SqliteError(db_, "load tasks");
  return out;
}

absl::StatusOr<std::vector<TaskRecord>> TaskStore::LoadTasks() const {
  std::lock_guard<std::mutex> lock(mu_);
  return SelectTasksLocked("FROM tasks ORDER BY submit_order", [](sqlite3_stmt*) {});
}

absl::StatusOr<std::vector<TaskRecord>> TaskStore::LoadUnfinishedTasks() const {
  std::lock_guard<std::mutex> lock(mu_);
  return SelectTasksLocked("FROM tasks WHERE state IN (?1, ?2) ORDER BY submit_order",
                           [](sqlite3_stmt* st) {
                             sqlite3_bind_int64(st, 1, static_cast<int64_t>(TaskState::kQueued));
                             sqlite3_bind_int64(st, 2, static_cast<int64_t>(TaskState::kRunning));
                           });
}

absl::StatusOr<TaskRecord> TaskStore::LoadTask(const std::string& task_id) const {
  std::lock_guard<std::mutex> lock(mu_);
  absl::StatusOr<std::vector<TaskRecord>> rows =
      SelectTasksLocked("FROM tasks WHERE id = ?1", [&](sqlite3_stmt* st) {
        sqlite3_bind_text(st, 1, task_id.data(), static_cast<int>(task_id.size()),
                          SQLITE_TRANSIENT);
      });
  if (!rows.ok()) return rows.status();
  if (rows->empty()) return absl::NotFoundError(absl::StrCat("task_id '", task_id, "' not stored"));
  return std::move(rows->front());
}

absl::StatusOr<std::vector<TaskRecord>> TaskStore::LoadNewestTasks(std::optional<TaskState> state,
                                                                   int limit) const {
  if (limit < 1) return absl::InvalidArgumentError(absl::StrCat("limit must be >= 1, got ", limit));
  std::lock_guard<std::mutex> lock(mu_);
  // Newest first through the submit_order indexes, then turned back into submission order.
  absl::StatusOr<std::vector<TaskRecord>> rows =
      SelectTasksLocked(state ? "FROM tasks WHERE state = ?2 ORDER BY submit_order DESC LIMIT ?1"
                              : "FROM tasks ORDER BY submit_order DESC LIMIT ?1",
                        [&](sqlite3_stmt* st) {
                          sqlite3_bind_int64(st, 1, limit);
                          if (state) sqlite3_bind_int64(st, 2, static_cast<int64_t>(*state));
                        });
  if (!rows.ok()) return rows.status();
  std::reverse(rows->begin(), rows->end());
  return rows;
}

absl::StatusOr<int64_t> TaskStore::PruneFinishedTasks(int64_t keep) {
  if (keep < 0) return absl::InvalidArgumentError(absl::StrCat("keep must be >= 0, got ", keep));
  std::lock_guard<std::mutex> lock(mu_);
  // The finished tasks past the newest `keep`, through the (state, submit_order) index.
  const std::string doomed = absl::StrCat(
      "SELECT id FROM tasks WHERE state IN (", static_cast<int>(TaskState::kSucceeded), ", ",
      static_cast<int>(TaskState::kFailed), ", ", static_cast<int>(TaskState::kCancelled),
      ") ORDER BY submit_order DESC LIMIT -1 OFFSET ", keep);
  RETURN_IF_ERROR(Exec("BEGIN IMMEDIATE"));
  const absl::Status events =
      Exec(absl::StrCat("DELETE FROM events WHERE task_id IN (", doomed, ")").c_str());
  const absl::Status tasks =
      events.ok() ? Exec(absl::StrCat("DELETE FROM tasks WHERE id IN (", doomed, ")").c_str())
                  : events;
  if (!tasks.ok()) {
    (void)Exec("ROLLBACK");
    return tasks;
  }
  const int64_t deleted = sqlite3_changes(db_);
  RETURN_IF_ERROR(Exec("COMMIT"));
  return deleted;
}

absl::StatusOr<int64_t> TaskStore::MaxSubmitOrder() const {
  std::lock_guard<std::mutex> lock(mu_);
  Statement st(db_, "SELECT COALESCE(MAX(submit_order), 0) FROM tasks");
  if (!st.ok()) return SqliteError(db_, "prepare max order");
  if (sqlite3_step(st.get()) != SQLITE_ROW) return SqliteError(db_, "max order");
  return st.Int(0);
}

absl::StatusOr<std::vector<TaskEvent>> TaskStore::LoadEvents(const std::string& task_id,
                                                             int64_t from_sequence) const {
  std::lock_guard<std::mutex> lock(mu_);
  Statement st(db_,
               "SELECT json FROM events WHERE task_id = ?1 AND sequence >= ?2 ORDER BY sequence");
  if (!st.ok()) return SqliteError(db_, "prepare events");
  st.Bind(1, task_id);
  st.Bind(2, from_sequence);
  std::vector<TaskEvent> out;
  int rc;
  while ((rc = sqlite3_step(st.get())) == SQLITE_ROW) {
    absl::StatusOr<TaskEvent> e = TaskEventFromJson(st.Text(0));
    if (!e.ok()) return absl::InternalError(absl::StrCat("stored event: ", e.status().message()));
    out.push_back(std::move(*e));
  }
  if (rc != SQLITE_DONE) return SqliteError(db_, "load events");
  return out;
}

absl::StatusOr<std::optional<std::string>> TaskStore::FindByIdempotencyKey(
    const std::string& client_id, const std::string& key) const {
  std::lock_guard<std::mutex> lock(mu_);
  Statement st(db_, "SELECT id FROM tasks WHERE client_id = ?1 AND idempotency_key = ?2");
  if (!st.ok()) return SqliteError(db_, "prepare idempotency");
  st.Bind(1, client_id);
  st.Bind(2, key);
  const int rc = sqlite3_step(st.get());
  if (rc == SQLITE_ROW) return std::optional<std::string>(st.Text(0));
  if (rc != SQLITE_DONE) return SqliteError(db_, "idempotency lookup");
  return std::optional<std::string>();
}

}  // namespace clasp::coordinator
