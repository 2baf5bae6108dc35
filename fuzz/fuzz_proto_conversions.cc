// The proto-to-domain converters every service runs on its requests: the first byte picks
// the message type, the rest is parsed as that message (as gRPC would deliver it) and
// converted. Images decode through OpenCV, so the frame is capped to what one fuzz input
// can describe.
#include <cstddef>
#include <cstdint>

#include "clasp/v1/common.pb.h"
#include "services/common/grpc/proto_conversions.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace clasp;
  if (size < 1) return 0;
  const uint8_t kind = data[0];
  const void* body = data + 1;
  const int body_size = static_cast<int>(size - 1);
  switch (kind % 7) {
    case 0: {
      v1::Scene m;
      if (m.ParseFromArray(body, body_size)) (void)FromProtoScene(m, "scene");
      break;
    }
    case 1: {
      v1::Frame m;
      if (m.ParseFromArray(body, body_size)) (void)FromProtoFrame(m, "frame");
      break;
    }
    case 2: {
      v1::GraspDecision m;
      if (m.ParseFromArray(body, body_size)) (void)FromProtoDecision(m, "decision");
      break;
    }
    case 3: {
      v1::Judgement m;
      if (m.ParseFromArray(body, body_size)) (void)FromProtoJudgement(m, "judgement");
      break;
    }
    case 4: {
      v1::Zone m;
      if (m.ParseFromArray(body, body_size)) (void)FromProtoZone(m, "zone");
      break;
    }
    case 5: {
      v1::CameraInfo m;
      if (m.ParseFromArray(body, body_size)) (void)FromProtoCamera(m, "camera");
      break;
    }
    default: {
      v1::RleMask m;
      if (m.ParseFromArray(body, body_size)) (void)FromProtoRle(m, "mask");
      break;
    }
  }
  return 0;
}
