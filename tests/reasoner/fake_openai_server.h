#pragma once
// A tiny scripted HTTP/1.1 server on 127.0.0.1 (port 0 = any free port) that plays an
// OpenAI-compatible chat-completions endpoint for the VLM backend tests: one thread serves one
// connection at a time, answers with the next scripted reply (status, body, delay) and records
// every request (method, path, headers with lower-case names, body).

#include <atomic>
#include <deque>
#include <map>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

namespace clasp::testing {

struct ScriptedReply {
  int status = 200;
  std::string body;
  int delay_ms = 0;  // wait this long before answering (a hang when longer than the client waits)
};

// The chat-completions envelope carrying `content` as choices[0].message.content.
std::string ChatEnvelope(const std::string& content);

struct RecordedRequest {
  std::string method;
  std::string path;
  std::map<std::string, std::string> headers;
  std::string body;
};

class FakeOpenAiServer {
 public:
  FakeOpenAiServer();
  ~FakeOpenAiServer();
  FakeOpenAiServer(const FakeOpenAiServer&) = delete;
  FakeOpenAiServer& operator=(const FakeOpenAiServer&) = delete;

  int port() const { return port_; }
  std::string base_url() const;  // "http://127.0.0.1:<port>/v1"
  void Push(ScriptedReply reply);
  // Replies with HTTP 500 "no scripted reply" once the script is exhausted.
  std::vector<RecordedRequest> requests() const;

 private:
  void Serve();
  void Handle(int fd);

  int listen_fd_ = -1;
  int port_ = 0;
  std::atomic<bool> stop_{false};
  mutable std::mutex mu_;
  std::deque<ScriptedReply> script_;
  std::vector<RecordedRequest> requests_;
  std::thread thread_;
};

}  // namespace clasp::testing
