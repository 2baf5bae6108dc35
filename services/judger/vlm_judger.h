#pragma once
// Optional VLM judging backend over the OpenAI-compatible chat client it shares with the
// reasoner (services/common/vlm): the analytic Judge() runs first (validation, geometry,
// placement IoU); the VLM gets both images, the executed grasp and the analytic evidence, and
// answers a small JSON verdict contract. An invalid reply or an unavailable endpoint falls back
// to the analytic judgement (rationale prefixed "VLM judge fallback").

#include <string>

#include "absl/status/statusor.h"
#include "services/common/vlm/chat_client.h"
#include "services/judger/judger.h"

namespace clasp::judger {

// Parses the verdict contract: {"verdict": "SUCCESS"|"ADJUSTMENT_NEEDED"|"OBJECT_REMOVED",
// "rationale": string, "shift_px": [du, dv], "rotate_rad": number, "width_change_m": number}
// (raw or fenced; shift/rotate/width optional, default 0). INVALID_ARGUMENT naming the field.
absl::StatusOr<Judgement> VerdictFromJson(const std::string& reply);

// Judges with the VLM. Errors are those of Judge() (bad input), DEADLINE_EXCEEDED and CANCELLED;
// every other failure falls back to the analytic judgement. The correction is bounded by
// config.max_shift_m / max_rotate_rad; placement IoU and zone flag come from the geometry.
absl::StatusOr<Judgement> JudgeWithVlm(const JudgeInput& input, const JudgerConfig& config,
                                       const vlm::ChatClient& client,
                                       const vlm::ChatCallOptions& options);

}  // namespace clasp::judger
