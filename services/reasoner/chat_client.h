#pragma once
// A minimal OpenAI-compatible chat-completions client over libcurl: POST
// {base_url}/chat/completions with a JSON body, bearer API key from an environment variable,
// connect and total timeouts bounded by the caller's deadline, retries with exponential backoff
// for HTTP 429, 5xx and timeouts, and cancellation checked during the transfer.

#include <atomic>
#include <functional>
#include <optional>
#include <string>

#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "nlohmann/json.hpp"
#include "opencv2/core.hpp"
#include "services/reasoner/reasoner_config.h"

namespace clasp::reasoner {

// An RGB image as a PNG data URL, the form chat-completions APIs take images in.
std::string PngDataUrl(const cv::Mat& rgb);

struct ChatCallOptions {
  std::optional<absl::Time> deadline;  // hard: DEADLINE_EXCEEDED once passed
  std::function<bool()> cancelled;     // polled during transfers and backoff sleeps
};

class ChatClient {
 public:
  // The API key is read once, here, from the env var named by config.api_key_env (empty when
  // unset: no Authorization header). The key is never logged or put in a status message.
  explicit ChatClient(VlmConfig config);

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
  VlmConfig config_;
  std::string api_key_;
  mutable std::atomic<int> requests_sent_{0};
};

}  // namespace clasp::reasoner
