// The VLM backend against a local fake OpenAI-compatible endpoint: every reply shape the contract
// names is handled as specified, within bounded time.
#include <atomic>
#include <chrono>
#include <cstdlib>
#include <thread>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "nlohmann/json.hpp"
#include "services/reasoner/constraint_predicates.h"
#include "services/reasoner/decision_json.h"
#include "services/reasoner/reasoner.h"
#include "tests/reasoner/fake_openai_server.h"
#include "tests/reasoner/synthetic_scene.h"
#include "tests/status_matchers.h"

namespace clasp::reasoner {
namespace {

using ::clasp::testing::ChatEnvelope;
using ::clasp::testing::FakeOpenAiServer;
using ::clasp::testing::ScriptedReply;
using ::clasp::testing::StatusIs;
using ::testing::HasSubstr;
using ::testing::Not;

constexpr char kKeyEnv[] = "CLASP_TEST_VLM_API_KEY";
constexpr char kKey[] = "sk-test-0123456789";

Scene TestScene() {
  testing::SceneBuilder b;
  testing::SyntheticObject block;
  block.cls = ObjectClass::kCuboid;
  block.footprint_B = testing::Transform(testing::RectangleFootprint(0.08, 0.03), {0.30, 0.0}, 0.3);
  block.height_m = 0.03;
  b.Add(block);
  testing::SyntheticObject banana;
  banana.cls = ObjectClass::kBanana;
  banana.footprint_B =
      testing::Transform(testing::EllipseFootprint(0.14, 0.035), {0.30, 0.15}, -0.4);
  banana.colour_rgb = {230, 210, 40};
  b.Add(banana);
  b.AddZone(Category::kBlocks, {0.45, -0.2}, {0.1, 0.1});
  b.AddZone(Category::kToys, {0.15, -0.2}, {0.1, 0.1});
  return b.Build();
}

class VlmBackendTest : public ::testing::Test {
 protected:
  void SetUp() override {
    ::setenv(kKeyEnv, kKey, 1);
    scene_ = TestScene();
    auto analytic = Reasoner::Create(ReasonerConfig{});
    ASSERT_TRUE(analytic.ok());
    auto d = (*analytic)->Reason(scene_, 1, "put the block away", FeedbackMemory{});
    ASSERT_TRUE(d.ok()) << d.status();
    good_ = *d;
    good_.source = DecisionSource::kUnspecified;
  }

  ReasonerConfig VlmConfigFor(bool prior = true) const {
    ReasonerConfig c;
    c.backend = Backend::kVlm;
    c.vlm.base_url = server_.base_url();
    c.vlm.model = "fake-vlm";
    c.vlm.api_key_env = kKeyEnv;
    c.vlm.include_perception_prior = prior;
    c.vlm.max_retries = 2;
    c.vlm.max_reasks = 2;
    c.vlm.initial_backoff = absl::Milliseconds(20);
    c.vlm.request_timeout = absl::Seconds(5);
    return c;
  }

  absl::StatusOr<GraspDecision> Run(const ReasonerConfig& c, const ReasonOptions& o = {}) {
    auto r = Reasoner::Create(c);
    if (!r.ok()) return r.status();
    return (*r)->Reason(scene_, 1, "put the block away", FeedbackMemory{}, o);
  }

  // The good decision with its contacts replaced (centre and angle follow in the JSON).
  std::string Reply(const ImageGrasp& g, double width_m = -1) const {
    GraspDecision d = good_;
    d.grasp = g;
    if (width_m > 0) d.width_m = width_m;
    return ChatEnvelope(DecisionToJson(d));
  }

  FakeOpenAiServer server_;
  Scene scene_;
  GraspDecision good_;
};

TEST_F(VlmBackendTest, ValidReplyIsAcceptedAndTheRequestIsWellFormed) {
  server_.Push({200, ChatEnvelope(DecisionToJson(good_))});
  auto d = Run(VlmConfigFor());
  ASSERT_TRUE(d.ok()) << d.status();
  EXPECT_EQ(d->source, DecisionSource::kVlm);
  EXPECT_EQ(d->grasp.p1_px, good_.grasp.p1_px);
  EXPECT_EQ(d->grasp.p2_px, good_.grasp.p2_px);
  const auto reqs = server_.requests();
  ASSERT_EQ(reqs.size(), 1u);
  EXPECT_EQ(reqs[0].method, "POST");
  EXPECT_EQ(reqs[0].path, "/v1/chat/completions");
  EXPECT_EQ(reqs[0].headers.at("authorization"), std::string("Bearer ") + kKey);
  const nlohmann::json body = nlohmann::json::parse(reqs[0].body);
  EXPECT_EQ(body["model"], "fake-vlm");
  ASSERT_EQ(body["messages"].size(), 2u);
  EXPECT_EQ(body["messages"][0]["role"], "system");
  EXPECT_THAT(body["messages"][0]["content"].get<std::string>(), HasSubstr("\"p1_px\""));
  const auto& user = body["messages"][1]["content"];
  EXPECT_THAT(user[0]["text"].get<std::string>(), HasSubstr("put the block away"));
  EXPECT_THAT(user[0]["text"].get<std::string>(), HasSubstr("Perception prior P"));
  EXPECT_THAT(user[0]["text"].get<std::string>(), HasSubstr("id 2: banana"));
  EXPECT_THAT(user[1]["image_url"]["url"].get<std::string>(),
              ::testing::StartsWith("data:image/png;base64,iVBOR"));
}

TEST_F(VlmBackendTest, PerceptionPriorIsLeftOutWhenDisabled) {
  server_.Push({200, ChatEnvelope(DecisionToJson(good_))});
  auto d = Run(VlmConfigFor(/*prior=*/false));
  ASSERT_TRUE(d.ok()) << d.status();
  const auto reqs = server_.requests();
  ASSERT_EQ(reqs.size(), 1u);
  EXPECT_THAT(reqs[0].body, Not(HasSubstr("Perception prior")));
  EXPECT_THAT(reqs[0].body, Not(HasSubstr("id 2: banana")));
  EXPECT_THAT(reqs[0].body, HasSubstr("data:image/png;base64,"));
}

TEST_F(VlmBackendTest, FencedReplyIsAccepted) {
  server_.Push({200, ChatEnvelope("```json\n" + DecisionToJson(good_) + "\n```")});
  auto d = Run(VlmConfigFor());
  ASSERT_TRUE(d.ok()) << d.status();
  EXPECT_EQ(d->source, DecisionSource::kVlm);
  EXPECT_EQ(server_.requests().size(), 1u);
}

// Each invalid reply is re-asked with its violation stated; a valid second reply is accepted.
TEST_F(VlmBackendTest, InvalidRepliesAreReaskedWithTheViolation) {
  const ImageGrasp g = good_.grasp;
  const Eigen::Vector2d dir = (g.p2_px - g.p1_px).normalized();
  std::string nan_json = DecisionToJson(good_);
  nan_json.replace(
      nan_json.find("\"width_m\":") + 10,
      nan_json.find(',', nan_json.find("\"width_m\":")) - (nan_json.find("\"width_m\":") + 10),
      "NaN");
  const std::vector<std::pair<std::string, std::string>> cases = {
      {ChatEnvelope(nan_json), "\"width_m\""},
      {Reply({Eigen::Vector2d(-20, 10), Eigen::Vector2d(-5, 12)}), "outside the 256x256 image"},
      {Reply({g.p1_px + Eigen::Vector2d(70, 70), g.p2_px + Eigen::Vector2d(70, 70)}),
       "outside the target's mask"},
      {Reply({g.center_px() - 20 * dir, g.center_px() + 20 * dir}, 0.03), "width between"},
      {ChatEnvelope("{\"grasp\": {\"u\": 1, \"v\": 2}}"), "\"target_id\" is missing"},
      {"", "empty body"},
      {ChatEnvelope(""), "reply is empty"},
  };
  for (const auto& [reply, violation] : cases) {
    FakeOpenAiServer server;
    server.Push({200, reply});
    server.Push({200, ChatEnvelope(DecisionToJson(good_))});
    ReasonerConfig c = VlmConfigFor();
    c.vlm.base_url = server.base_url();
    auto r = Reasoner::Create(c);
    ASSERT_TRUE(r.ok());
    std::vector<std::string> violations;
    auto d = (*r)->ReasonStream(scene_, 1, "put the block away", FeedbackMemory{}, {},
                                [&](const ReasonEvent& e) {
                                  if (e.kind == ReasonEvent::Kind::kVlmReply) {
                                    violations.push_back(e.violations);
                                  }
                                  return true;
                                });
    ASSERT_TRUE(d.ok()) << violation << ": " << d.status();
    EXPECT_EQ(d->source, DecisionSource::kVlm) << violation;
    const auto reqs = server.requests();
    ASSERT_EQ(reqs.size(), 2u) << violation;
    const nlohmann::json second = nlohmann::json::parse(reqs[1].body);
    ASSERT_EQ(second["messages"].size(), 4u);
    EXPECT_THAT(second["messages"][3]["content"].get<std::string>(),
                HasSubstr("violates the contract"));
    EXPECT_THAT(second["messages"][3]["content"].get<std::string>(), HasSubstr(violation));
    ASSERT_EQ(violations.size(), 2u);
    EXPECT_THAT(violations[0], HasSubstr(violation));
    EXPECT_EQ(violations[1], "");
  }
}

TEST_F(VlmBackendTest, PersistentlyInvalidRepliesFallBackToTheNearestAnalyticCandidate) {
  // Always outside the mask, 70 px off the good grasp: re-asked twice, then replaced.
  const ImageGrasp off{good_.grasp.p1_px + Eigen::Vector2d(70, 70),
                       good_.grasp.p2_px + Eigen::Vector2d(70, 70)};
  for (int i = 0; i < 3; ++i) server_.Push({200, Reply(off)});
  auto d = Run(VlmConfigFor());
  ASSERT_TRUE(d.ok()) << d.status();
  EXPECT_EQ(d->source, DecisionSource::kVlmFallbackAnalytic);
  EXPECT_EQ(server_.requests().size(), 3u);
  EXPECT_THAT(d->rationale, HasSubstr("VLM fallback (3 invalid replies"));
  auto view = BuildTargetView(scene_, 1);
  ASSERT_TRUE(view.ok());
  EXPECT_TRUE(CheckDecision(*view, *d, ReasonerConfig{}).empty());
}

TEST_F(VlmBackendTest, RateLimitIsRetriedWithBackoff) {
  server_.Push({429, "{\"error\": \"slow down\"}"});
  server_.Push({200, ChatEnvelope(DecisionToJson(good_))});
  const auto t0 = std::chrono::steady_clock::now();
  auto d = Run(VlmConfigFor());
  ASSERT_TRUE(d.ok()) << d.status();
  EXPECT_EQ(d->source, DecisionSource::kVlm);
  EXPECT_EQ(server_.requests().size(), 2u);
  EXPECT_GE(std::chrono::steady_clock::now() - t0, std::chrono::milliseconds(20));
}

TEST_F(VlmBackendTest, ServerErrorsFallBackOrFailAsConfigured) {
  for (int i = 0; i < 3; ++i) server_.Push({500, "{\"error\": \"boom\"}"});
  auto d = Run(VlmConfigFor());
  ASSERT_TRUE(d.ok()) << d.status();
  EXPECT_EQ(d->source, DecisionSource::kVlmFallbackAnalytic);
  EXPECT_THAT(d->rationale, HasSubstr("HTTP 500"));
  EXPECT_EQ(server_.requests().size(), 3u);  // 1 + max_retries

  FakeOpenAiServer strict_server;
  for (int i = 0; i < 3; ++i) strict_server.Push({503, "{}"});
  ReasonerConfig c = VlmConfigFor();
  c.vlm.base_url = strict_server.base_url();
  c.vlm.fallback_on_unavailable = false;
  auto e = Run(c);
  EXPECT_THAT(e, StatusIs(absl::StatusCode::kUnavailable, HasSubstr("HTTP 503")));
  EXPECT_THAT(std::string(e.status().message()), Not(HasSubstr(kKey)));
}

TEST_F(VlmBackendTest, UnauthorisedDoesNotLeakTheKey) {
  server_.Push({401, "{\"error\": \"bad key\"}"});
  auto d = Run(VlmConfigFor());
  EXPECT_THAT(d, StatusIs(absl::StatusCode::kUnauthenticated, HasSubstr("401")));
  EXPECT_THAT(std::string(d.status().message()), Not(HasSubstr(kKey)));
}

TEST_F(VlmBackendTest, HangPastTheDeadlineIsDeadlineExceededInBoundedTime) {
  server_.Push({200, ChatEnvelope(DecisionToJson(good_)), 5000});
  ReasonOptions o;
  o.deadline = absl::Now() + absl::Milliseconds(400);
  const auto t0 = std::chrono::steady_clock::now();
  auto d = Run(VlmConfigFor(), o);
  const auto took = std::chrono::steady_clock::now() - t0;
  EXPECT_THAT(d, StatusIs(absl::StatusCode::kDeadlineExceeded, HasSubstr("deadline")));
  EXPECT_LT(took, std::chrono::milliseconds(1500));
  EXPECT_GE(took, std::chrono::milliseconds(350));
}

TEST_F(VlmBackendTest, RequestTimeoutWithoutDeadlineRetriesThenFallsBack) {
  ReasonerConfig c = VlmConfigFor();
  c.vlm.request_timeout = absl::Milliseconds(200);
  c.vlm.max_retries = 1;
  server_.Push({200, ChatEnvelope(DecisionToJson(good_)), 3000});
  server_.Push({200, ChatEnvelope(DecisionToJson(good_)), 3000});
  const auto t0 = std::chrono::steady_clock::now();
  auto d = Run(c);
  ASSERT_TRUE(d.ok()) << d.status();
  EXPECT_EQ(d->source, DecisionSource::kVlmFallbackAnalytic);
  EXPECT_THAT(d->rationale, HasSubstr("unavailable"));
  EXPECT_LT(std::chrono::steady_clock::now() - t0, std::chrono::milliseconds(2500));
}

TEST_F(VlmBackendTest, CancellationAbortsTheTransfer) {
  server_.Push({200, ChatEnvelope(DecisionToJson(good_)), 5000});
  std::atomic<bool> cancel{false};
  std::thread canceller([&] {
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
    cancel = true;
  });
  ReasonOptions o;
  o.cancelled = [&] { return cancel.load(); };
  const auto t0 = std::chrono::steady_clock::now();
  auto d = Run(VlmConfigFor(), o);
  canceller.join();
  EXPECT_THAT(d, StatusIs(absl::StatusCode::kCancelled, HasSubstr("cancelled")));
  EXPECT_LT(std::chrono::steady_clock::now() - t0, std::chrono::milliseconds(1500));
}

TEST_F(VlmBackendTest, FeedbackMemoryIsInThePrompt) {
  FeedbackMemory memory;
  Judgement j;
  j.verdict = Verdict::kAdjustmentNeeded;
  j.rationale = "the cuboid slipped: contact 1.2 cm off its centre of mass";
  ASSERT_TRUE(memory.Record(scene_, good_, j).ok());
  auto r = Reasoner::Create(VlmConfigFor());
  ASSERT_TRUE(r.ok());
  auto messages = (*r)->BuildVlmMessages(scene_, 1, "put the block away", memory);
  ASSERT_TRUE(messages.ok());
  const std::string text = (*messages)[1]["content"][0]["text"];
  EXPECT_THAT(text, HasSubstr("Feedback from previous attempts"));
  EXPECT_THAT(text, HasSubstr("ADJUSTMENT_NEEDED: the cuboid slipped"));
  Scene no_rgb = scene_;
  no_rgb.rgb.release();
  EXPECT_THAT((*r)->BuildVlmMessages(no_rgb, 1, "x", memory),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("scene.rgb")));
}

}  // namespace
}  // namespace clasp::reasoner
