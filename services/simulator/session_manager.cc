#include "services/simulator/session_manager.h"

#include <utility>

#include "absl/strings/str_cat.h"
#include "services/common/status_macros.h"

namespace clasp::sim {
std::string QuotedSessionId(const std::string& session_id) {
  constexpr size_t kMaxQuoted = 64;
  if (session_id.size() <= kMaxQuoted) return absl::StrCat("'", session_id, "'");
  return absl::StrCat("'", session_id.substr(0, kMaxQuoted), "...' (", session_id.size(),
                      " bytes)");
}

SessionManager::Lease::Lease(std::shared_ptr<Session> s, std::unique_lock<std::mutex> lock,
                             std::function<absl::Time()> clock)
    : session_(std::move(s)), lock_(std::move(lock)), clock_(std::move(clock)) {
  EnsureOdeThreadData();
}

SessionManager::Lease::~Lease() {
  if (session_ != nullptr && lock_.owns_lock()) session_->last_used = clock_();
}

SessionManager::SessionManager(SessionOptions options, std::function<absl::Time()> clock)
    : options_(options), clock_(std::move(clock)) {}

absl::StatusOr<std::string> SessionManager::CreateSession() {
  ExpireIdle();
  EnsureOdeThreadData();
  std::lock_guard<std::mutex> lock(mu_);
  if (static_cast<int>(sessions_.size()) >= options_.max_sessions) {
    return absl::ResourceExhaustedError(
        absl::StrCat("sessions: all ", options_.max_sessions, " sessions are in use"));
  }
  auto session = std::make_shared<Session>();
  session->id = absl::StrCat("session-", next_id_++);
  session->last_used = clock_();
  sessions_[session->id] = session;
  return session->id;
}

absl::StatusOr<std::shared_ptr<SessionManager::Session>> SessionManager::Find(
    const std::string& session_id) const {
  std::lock_guard<std::mutex> lock(mu_);
  auto it = sessions_.find(session_id);
  if (it == sessions_.end()) {
    return absl::NotFoundError(
        absl::StrCat("session_id: no session ", QuotedSessionId(session_id)));
  }
  return it->second;
}

absl::StatusOr<SessionManager::Lease> SessionManager::Acquire(const std::string& session_id) {
  absl::StatusOr<std::shared_ptr<Session>> s = Find(session_id);
  if (!s.ok()) return s.status();
  std::unique_lock<std::mutex> lock((*s)->mu);
  // Closed while we waited?
  if (!Find(session_id).ok()) {
    return absl::NotFoundError(
        absl::StrCat("session_id: session ", QuotedSessionId(session_id), " closed"));
  }
  return Lease(*s, std::move(lock), clock_);
}

absl::StatusOr<SessionManager::Lease> SessionManager::TryAcquire(const std::string& session_id) {
  absl::StatusOr<std::shared_ptr<Session>> s = Find(session_id);
  if (!s.ok()) return s.status();
  std::unique_lock<std::mutex> lock((*s)->mu, std::try_to_lock);
  if (!lock.owns_lock()) {
    return absl::FailedPreconditionError(
        absl::StrCat("session_id: session '", session_id, "' is in use"));
  }
  return Lease(*s, std::move(lock), clock_);
}

absl::Status SessionManager::CloseSession(const std::string& session_id) {
  std::shared_ptr<Session> doomed;
  {
    std::lock_guard<std::mutex> lock(mu_);
    auto it = sessions_.find(session_id);
    if (it == sessions_.end()) {
      return absl::NotFoundError(
          absl::StrCat("session_id: no session ", QuotedSessionId(session_id)));
    }
    doomed = std::move(it->second);
    sessions_.erase(it);
  }
  // The world is destroyed (with ODE data for this thread) when the last holder lets go.
  EnsureOdeThreadData();
  return absl::OkStatus();
}

absl::Status SessionManager::Touch(const std::string& session_id) {
  ASSIGN_OR_RETURN(const std::shared_ptr<Session> s, Find(session_id));
  std::unique_lock<std::mutex> lock(s->mu, std::try_to_lock);
  if (lock.owns_lock()) s->last_used = clock_();
  return absl::OkStatus();
}

int SessionManager::ExpireIdle() {
  std::vector<std::shared_ptr<Session>> doomed;
  {
    std::lock_guard<std::mutex> lock(mu_);
    const absl::Time now = clock_();
    for (auto it = sessions_.begin(); it != sessions_.end();) {
      std::unique_lock<std::mutex> session_lock(it->second->mu, std::try_to_lock);
      if (session_lock.owns_lock() && now - it->second->last_used > options_.idle_timeout) {
        session_lock.unlock();
        doomed.push_back(std::move(it->second));
        it = sessions_.erase(it);
      } else {
        ++it;
      }
    }
  }
  EnsureOdeThreadData();
  return static_cast<int>(doomed.size());
}

std::vector<std::string> SessionManager::SessionIds() const {
  std::lock_guard<std::mutex> lock(mu_);
  std::vector<std::string> ids;
  for (const auto& [id, s] : sessions_) ids.push_back(id);
  return ids;
}

}  // namespace clasp::sim
