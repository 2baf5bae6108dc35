#include "services/common/vlm/chat_client.h"

#include <curl/curl.h>

#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <mutex>
#include <thread>
#include <utility>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"

namespace clasp::vlm {
namespace {

void GlobalInitOnce() {
  static std::once_flag once;
  std::call_once(once, [] { curl_global_init(CURL_GLOBAL_DEFAULT); });
}

size_t WriteBody(char* data, size_t size, size_t n, void* user) {
  static_cast<std::string*>(user)->append(data, size * n);
  return size * n;
}

struct Progress {
  const ChatCallOptions* options;
  bool cancelled = false;
};

int OnProgress(void* user, curl_off_t, curl_off_t, curl_off_t, curl_off_t) {
  auto* p = static_cast<Progress*>(user);
  if (p->options->cancelled && p->options->cancelled()) {
    p->cancelled = true;
    return 1;  // non-zero aborts the transfer
  }
  return 0;
}

// Sleeps up to `d`, waking early for cancellation. False when cancelled.
bool SleepFor(absl::Duration d, const ChatCallOptions& options) {
  const absl::Time until = absl::Now() + d;
  while (absl::Now() < until) {
    if (options.cancelled && options.cancelled()) return false;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  return true;
}

}  // namespace

ChatClient::ChatClient(ChatConfig config) : config_(std::move(config)) {
  GlobalInitOnce();
  if (!config_.api_key_env.empty()) {
    if (const char* key = std::getenv(config_.api_key_env.c_str())) api_key_ = key;
  }
}

absl::StatusOr<std::string> ChatClient::Complete(const nlohmann::json& messages,
                                                 const ChatCallOptions& options) const {
  nlohmann::json body;
  body["model"] = config_.model;
  body["messages"] = messages;
  body["temperature"] = config_.temperature;
  body["max_tokens"] = config_.max_tokens;
  const std::string payload = body.dump();
  const std::string url = absl::StrCat(config_.base_url, "/chat/completions");

  absl::Duration backoff = config_.initial_backoff;
  absl::Status last = absl::UnavailableError("no request sent");
  for (int attempt = 0; attempt <= config_.max_retries; ++attempt) {
    if (options.cancelled && options.cancelled()) return absl::CancelledError("VLM call cancelled");
    // Per-attempt budget: the request timeout, cut by the caller's deadline.
    absl::Duration budget = config_.request_timeout;
    if (options.deadline) {
      const absl::Duration left = *options.deadline - absl::Now();
      if (left <= absl::ZeroDuration()) {
        return absl::DeadlineExceededError("deadline passed before the VLM replied");
      }
      budget = std::min(budget, left);
    }
    CURL* curl = curl_easy_init();
    if (curl == nullptr) return absl::InternalError("curl_easy_init failed");
    std::string response;
    Progress progress{&options};
    curl_slist* headers = nullptr;
    headers = curl_slist_append(headers, "Content-Type: application/json");
    headers = curl_slist_append(headers, "Expect:");  // no 100-continue round trip
    const std::string auth = absl::StrCat("Authorization: Bearer ", api_key_);
    if (!api_key_.empty()) headers = curl_slist_append(headers, auth.c_str());
    curl_easy_setopt(curl, CURLOPT_URL, url.c_str());
    curl_easy_setopt(curl, CURLOPT_HTTPHEADER, headers);
    curl_easy_setopt(curl, CURLOPT_POST, 1L);
    curl_easy_setopt(curl, CURLOPT_POSTFIELDS, payload.data());
    curl_easy_setopt(curl, CURLOPT_POSTFIELDSIZE_LARGE, static_cast<curl_off_t>(payload.size()));
    curl_easy_setopt(curl, CURLOPT_WRITEFUNCTION, WriteBody);
    curl_easy_setopt(curl, CURLOPT_WRITEDATA, &response);
    curl_easy_setopt(curl, CURLOPT_NOSIGNAL, 1L);
    curl_easy_setopt(curl, CURLOPT_CONNECTTIMEOUT_MS,
                     // 0 would mean "no timeout" to curl: at least 1 ms.
                     std::max(1L, static_cast<long>(absl::ToInt64Milliseconds(
                                      std::min(config_.connect_timeout, budget)))));
    curl_easy_setopt(curl, CURLOPT_TIMEOUT_MS,
                     std::max(1L, static_cast<long>(absl::ToInt64Milliseconds(budget))));
    curl_easy_setopt(curl, CURLOPT_NOPROGRESS, 0L);
    curl_easy_setopt(curl, CURLOPT_XFERINFOFUNCTION, OnProgress);
    curl_easy_setopt(curl, CURLOPT_XFERINFODATA, &progress);
    ++requests_sent_;
    const CURLcode rc = curl_easy_perform(curl);
    long http = 0;
    curl_easy_getinfo(curl, CURLINFO_RESPONSE_CODE, &http);
    curl_slist_free_all(headers);
    curl_easy_cleanup(curl);

    bool retryable = false;
    if (progress.cancelled || rc == CURLE_ABORTED_BY_CALLBACK) {
      return absl::CancelledError("VLM call cancelled");
    }
    if (rc != CURLE_OK) {
      if (options.deadline && absl::Now() >= *options.deadline) {
        return absl::DeadlineExceededError(absl::StrCat(
            "deadline passed while waiting for the VLM (", curl_easy_strerror(rc), ")"));
      }
      last = absl::UnavailableError(
          absl::StrCat("VLM request to ", url, " failed: ", curl_easy_strerror(rc)));
      retryable = true;
    } else if (http == 429) {
      last = absl::ResourceExhaustedError("VLM endpoint rate-limited the request (HTTP 429)");
      retryable = true;
    } else if (http >= 500) {
      last = absl::UnavailableError(absl::StrCat("VLM endpoint returned HTTP ", http));
      retryable = true;
    } else if (http == 401) {
      return absl::UnauthenticatedError("VLM endpoint rejected the API key (HTTP 401)");
    } else if (http == 403) {
      return absl::PermissionDeniedError("VLM endpoint denied access (HTTP 403)");
    } else if (http >= 400) {
      return absl::InvalidArgumentError(
          absl::StrCat("VLM endpoint returned HTTP ", http, ": ", response.substr(0, 200)));
    } else {
      // HTTP 2xx: unwrap the chat-completions envelope.
      if (response.empty()) return absl::DataLossError("VLM reply has an empty body");
      const nlohmann::json j = nlohmann::json::parse(response, nullptr, false);
      if (j.is_discarded() || !j.is_object()) {
        return absl::DataLossError("VLM reply body is not a JSON chat-completions object");
      }
      const auto choices = j.find("choices");
      if (choices == j.end() || !choices->is_array() || choices->empty() ||
          !(*choices)[0].contains("message") || !(*choices)[0]["message"].contains("content") ||
          !(*choices)[0]["message"]["content"].is_string()) {
        return absl::DataLossError("VLM reply has no choices[0].message.content string");
      }
      return (*choices)[0]["message"]["content"].get<std::string>();
    }
    if (!retryable || attempt == config_.max_retries) break;
    // Exponential backoff, never past the deadline.
    absl::Duration wait = backoff;
    if (options.deadline) wait = std::min(wait, *options.deadline - absl::Now());
    if (!SleepFor(wait, options)) return absl::CancelledError("VLM call cancelled");
    backoff = std::min(2 * backoff, config_.max_backoff);
  }
  return last;
}

}  // namespace clasp::vlm
