#include "services/perception/grpc/perception_service.h"

#include <algorithm>
#include <string>

#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "services/common/grpc/proto_conversions.h"
#include "services/common/grpc/status_conversion.h"
#include "services/common/status_macros.h"
#include "services/perception/grpc/perception_metrics.h"

namespace clasp::perception {
namespace {

v1::ParsedInstruction ToProtoParsed(const ParsedInstruction& parsed,
                                    const std::optional<Zone>& destination) {
  v1::ParsedInstruction out;
  const ObjectReference& obj = parsed.target.object;
  if (obj.kind == TargetKind::kClass) out.set_target_label(ObjectClassName(obj.object_class));
  out.set_target_category(ToProtoCategory(obj.category));
  out.set_all_objects(obj.all);
  if (obj.colour != ColourName::kNone) out.add_attributes(ColourNameString(obj.colour));
  if (obj.size != SizeAttribute::kNone) out.add_attributes(SizeAttributeString(obj.size));
  if (obj.superlative != Superlative::kNone) {
    out.add_attributes(SuperlativeString(obj.superlative));
  }
  if (parsed.target.relation != SpatialRelation::kNone) {
    out.set_relation(SpatialRelationString(parsed.target.relation));
  }
  if (destination.has_value()) out.set_destination_zone(destination->name);
  out.set_description(parsed.Describe());
  return out;
}

// The oracle's per-object classes from the request's id -> label map.
absl::StatusOr<OracleInput> OracleFrom(const v1::PerceiveRequest& request) {
  OracleInput oracle;
  if (!request.frame().has_instance_ids()) {
    return absl::InvalidArgumentError("frame.instance_ids is required by the oracle backend");
  }
  ASSIGN_OR_RETURN(oracle.instance_ids,
                   FromProtoInstanceIds(request.frame().instance_ids(), "frame.instance_ids"));
  // Ranges first: the table is sized by the largest id.
  constexpr int kMaxOracleId = 99;
  for (const auto& [id, label] : request.oracle_labels()) {
    if (id <= 0 || id > kMaxOracleId) {
      return absl::InvalidArgumentError(
          absl::StrCat("oracle_labels: object id ", id, " must be in 1..", kMaxOracleId));
    }
  }
  int max_id = 0;
  for (const auto& [id, label] : request.oracle_labels()) max_id = std::max(max_id, id);
  oracle.classes.assign(max_id, ObjectClass::kUnknown);
  for (const auto& [id, label] : request.oracle_labels()) {
    const ObjectClass c = ObjectClassFromName(label);
    if (c == ObjectClass::kUnknown) {
      return absl::InvalidArgumentError(
          absl::StrCat("oracle_labels[", id, "]: unknown class '", label.substr(0, 64), "'"));
    }
    oracle.classes[id - 1] = c;
  }
  return oracle;
}

}  // namespace

PerceptionServiceImpl::PerceptionServiceImpl(Perceiver perceiver,
                                             PerceptionBackend default_backend,
                                             PerceiveOptions base_options)
    : perceiver_(std::move(perceiver)),
      default_backend_(default_backend),
      base_options_(std::move(base_options)) {}

absl::Status PerceptionServiceImpl::PerceiveOne(const v1::PerceiveRequest& request,
                                                StreamState* state,
                                                v1::PerceiveResponse* response) const {
  const absl::Time start = absl::Now();
  // The request outlives this call's use of its images: perceive them in place, uncopied.
  ASSIGN_OR_RETURN(const Scene frame,
                   FromProtoFrame(request.frame(), "frame", /*borrow_raw=*/true));
  PerceiveOptions options = base_options_;
  options.backend = default_backend_;
  if (!v1::PerceptionBackend_IsValid(request.backend())) {
    return absl::InvalidArgumentError(
        absl::StrCat("backend: unknown perception backend ", request.backend()));
  }
  if (request.backend() == v1::PERCEPTION_BACKEND_GEOMETRIC) {
    options.backend = PerceptionBackend::kGeometric;
  }
  if (request.backend() == v1::PERCEPTION_BACKEND_ORACLE) {
    options.backend = PerceptionBackend::kOracle;
  }
  for (int i = 0; i < request.zones_size(); ++i) {
    ASSIGN_OR_RETURN(Zone z, FromProtoZone(request.zones(i), absl::StrCat("zones[", i, "]")));
    options.zones.push_back(std::move(z));
  }
  OracleInput oracle;
  if (options.backend == PerceptionBackend::kOracle) {
    ASSIGN_OR_RETURN(oracle, OracleFrom(request));
    options.oracle = &oracle;
  }

  StreamState unary_state;
  ASSIGN_OR_RETURN(
      const PerceptionResult result,
      perceiver_.PerceiveWithState(frame.rgb, frame.depth, frame.camera, request.instruction(),
                                   options, state != nullptr ? state : &unary_state));
  CountPerceivedFrame(options.backend, absl::Now() - start);
  // An instruction whose target matches nothing is NOT_FOUND, naming what was seen.
  if (!request.instruction().empty() && !result.target_status.ok()) return result.target_status;

  // Results only, unless the client asks for its frame back (it already holds it).
  ASSIGN_OR_RETURN(*response->mutable_scene(),
                   ToProtoScene(result.scene, FrameEncoding{}, request.include_frame()));
  for (const TargetCandidate& c : result.candidates) {
    v1::TargetCandidate* out = response->add_candidates();
    out->set_object_id(c.object_id);
    out->set_score(c.score);
    out->set_reason(c.reason);
  }
  if (result.instruction.has_value()) {
    *response->mutable_parsed() = ToProtoParsed(*result.instruction, result.destination);
  }
  const double compute_s = absl::ToDoubleSeconds(absl::Now() - start);
  response->set_latency_s(compute_s);
  response->set_server_compute_s(compute_s);
  return absl::OkStatus();
}

grpc::Status PerceptionServiceImpl::Perceive(grpc::ServerContext* /*context*/,
                                             const v1::PerceiveRequest* request,
                                             v1::PerceiveResponse* response) {
  return GuardedStatus("Perceive", [&] { return PerceiveOne(*request, nullptr, response); });
}

grpc::Status PerceptionServiceImpl::StreamPerceive(
    grpc::ServerContext* context,
    grpc::ServerReaderWriter<v1::PerceiveResponse, v1::PerceiveRequest>* stream) {
  StreamState state;
  v1::PerceiveRequest request;
  while (!context->IsCancelled() && stream->Read(&request)) {
    v1::PerceiveResponse response;
    // A bad frame ends the stream with its error; the client may open a new one.
    const grpc::Status s =
        GuardedStatus("StreamPerceive", [&] { return PerceiveOne(request, &state, &response); });
    if (!s.ok()) return s;
    if (!stream->Write(response)) break;
  }
  return context->IsCancelled() ? grpc::Status(grpc::StatusCode::CANCELLED, "cancelled")
                                : grpc::Status::OK;
}

}  // namespace clasp::perception
