#pragma once
// A minimal OpenAI-compatible chat-completions client over libcurl: POST
// {base_url}/chat/completions with a JSON body, bearer API key from an environment variable,
// connect and total timeouts bounded by the caller's deadline, retries with exponential backoff
// for HTTP 429, 5xx and timeouts, and cancellation checked during the transfer. Shared by the
// reasoner's and the judger's VLM backends.

#include <atomic>
#include <functional>
#include <optional>
#include <string>

#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "nlohmann/json.hpp"

namespace clasp::vlm {

// The endpoint and how to talk to it. The reasoner's VlmConfig (reasoner_config.h) extends it
// with its own re-ask and fallback policy.
struct ChatConfig {
  std::string base_url = "http://127.0.0.1:8000/v1";  // POST {base_url}/chat/completions
  std::string model = "qwen2-vl-7b-instruct";
  std::string api_key_env = "CLASP_VLM_API_KEY";  // name of the env var holding the key
  absl::Duration connect_timeout = absl::Seconds(5);
  absl::Duration request_timeout = absl::Seconds(60);  // per HTTP attempt
  int max_retries = 3;                                 // for 429, 5xx and timeouts
  absl::Duration initial_backoff = absl::Milliseconds(200);
  absl::Duration max_backoff = absl::Seconds(5);
  double temperature = 0.0;
  int max_tokens = 1024;
};

struct ChatCallOptions {
  std::optional<absl::Time> deadline;  // hard: DEADLINE_EXCEEDED once passed
  std::function<bool()> cancelled;     // polled during transfers and backoff sleeps
};

class ChatClient {
 public:
  // The API key is read once, here, from the env var named by config.api_key_env (empty when
  // unset: no Authorization header). The key is never logged or put in a status message.
  explicit ChatClient(ChatConfig config);

  // Sends `messages` (an array of {role, content}) and returns choices[0].message.content.
  // Errors: DEADLINE_EXCEEDED (caller deadline passed), CANCELLED, UNAVAILABLE (connection
  // failures, 5xx or timeouts after config.max_retries retries), RESOURCE_EXHAUSTED (429 after
  // the retries), UNAUTHENTICATED / PERMISSION_DENIED (401 / 403), INVALID_ARGUMENT (other 4xx),
  // DATA_LOSS (HTTP 200 with an empty body, a non-JSON envelope or no message content).
  absl::StatusOr<std::string> Complete(const nlohmann::json& messages,
                                       const ChatCallOptions& options) const;

  // Number of HTTP requests sent so far (retries included).
  int requests_sent() const { return requests_sent_; }

 private:
  ChatConfig config_;
  std::string api_key_;
  mutable std::atomic<int> requests_sent_{0};
};

}  // namespace clasp::vlm
