#pragma once
// Many independent simulated worlds in one process, each with an id, its own lock (one owner
// at a time) and an idle expiry. The gRPC adapter holds one SessionManager; each RPC acquires
// the session it names for the duration of the call (or of one stream message).

#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/time/clock.h"
#include "absl/time/time.h"
#include "services/simulator/world.h"

namespace clasp::sim {

// A session id as error messages quote it: ids are short ("session-12"); a client's 10 MB
// string must not come back in a status (it would overflow the client's metadata limit), so
// long ones are cut to 64 bytes and their length.
std::string QuotedSessionId(const std::string& session_id);

struct SessionOptions {
  absl::Duration idle_timeout = absl::Minutes(10);  // sessions unused this long expire
  int max_sessions = 64;
};

class SessionManager {
 private:
  struct Session {
    std::string id;
    std::mutex mu;  // one owner at a time
    World world;
    absl::Time last_used;
  };

 public:
  // Exclusive access to one session's world while the lease lives (movable, not copyable).
  // Destroying the lease releases the lock and marks the session used now.
  class Lease {
   public:
    Lease(Lease&&) = default;
    Lease& operator=(Lease&&) = default;
    ~Lease();
    World& world() { return session_->world; }
    const std::string& id() const { return session_->id; }

   private:
    friend class SessionManager;
    Lease(std::shared_ptr<Session> s, std::unique_lock<std::mutex> lock,
          std::function<absl::Time()> clock);
    std::shared_ptr<Session> session_;
    std::unique_lock<std::mutex> lock_;
    std::function<absl::Time()> clock_;
  };

  // `clock` is injectable for tests.
  explicit SessionManager(
      SessionOptions options = {}, std::function<absl::Time()> clock = [] { return absl::Now(); });

  // Creates a session with an empty world (Reset it through a lease). Returns its id
  // ("session-<n>"). RESOURCE_EXHAUSTED when max_sessions are open (after expiring idle ones).
  absl::StatusOr<std::string> CreateSession();

  // Blocks until the session is free, then returns exclusive access. NOT_FOUND naming the
  // session id for unknown or expired ids.
  absl::StatusOr<Lease> Acquire(const std::string& session_id);

  // As Acquire, but FAILED_PRECONDITION instead of waiting when another owner holds it.
  absl::StatusOr<Lease> TryAcquire(const std::string& session_id);

  // Closes a session; a current lease holder keeps its world until it lets go. NOT_FOUND
  // for unknown ids.
  absl::Status CloseSession(const std::string& session_id);

  // Marks the session used now (a leased one is in use anyway). NOT_FOUND for unknown ids.
  absl::Status Touch(const std::string& session_id);

  absl::Duration idle_timeout() const { return options_.idle_timeout; }

  // Removes sessions idle longer than the timeout and not currently leased; returns how many.
  int ExpireIdle();

  std::vector<std::string> SessionIds() const;

 private:
  absl::StatusOr<std::shared_ptr<Session>> Find(const std::string& session_id) const;

  SessionOptions options_;
  std::function<absl::Time()> clock_;
  mutable std::mutex mu_;
  std::map<std::string, std::shared_ptr<Session>> sessions_;
  long next_id_ = 1;
};

}  // namespace clasp::sim
