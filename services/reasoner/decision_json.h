#pragma once
// The reasoner's JSON contract: the wire form of clasp::GraspDecision that every backend (and a
// VLM) must produce. The schema is documented in services/reasoner/README.md. Serialisation is
// deterministic (fixed key order, round-trip exact doubles).

#include <string>
#include "absl/strings/string_view.h"

#include "absl/status/statusor.h"
#include "services/common/grasp.h"

namespace clasp::reasoner {

// Serialises `decision` as one JSON object (keys in schema order, no whitespace). Non-finite
// numbers are written as null (so the parser rejects them).
std::string DecisionToJson(const GraspDecision& decision);

// Parses a reply that is either raw JSON or JSON fenced in markdown (```json ... ``` or ``` ...
// ```), with optional surrounding whitespace. Fails with INVALID_ARGUMENT whose message names the
// offending field for: empty text, malformed JSON, missing required fields, wrong types, NaN or
// infinite numbers, unknown class/category names, a centre or angle inconsistent with the
// contacts. Optional fields missing take their defaults (score 0, energy 0, no alternatives,
// source unspecified).
absl::StatusOr<GraspDecision> DecisionFromJson(absl::string_view reply);

const char* DecisionSourceName(DecisionSource source);
DecisionSource DecisionSourceFromName(absl::string_view name);

}  // namespace clasp::reasoner
