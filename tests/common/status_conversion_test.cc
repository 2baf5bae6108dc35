#include "services/common/grpc/status_conversion.h"

#include "gtest/gtest.h"

namespace clasp {
namespace {

TEST(StatusConversionTest, EveryCanonicalCodeRoundTrips) {
  for (int code = 0; code <= 16; ++code) {
    const absl::Status in(static_cast<absl::StatusCode>(code), code == 0 ? "" : "why");
    const grpc::Status g = ToGrpcStatus(in);
    EXPECT_EQ(static_cast<int>(g.error_code()), code);
    const absl::Status back = FromGrpcStatus(g);
    EXPECT_EQ(back, in) << "code " << code;
  }
}

TEST(StatusConversionTest, MessageIsKept) {
  const grpc::Status g = ToGrpcStatus(absl::InvalidArgumentError("frame.depth: empty"));
  EXPECT_EQ(g.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_EQ(g.error_message(), "frame.depth: empty");
}

}  // namespace
}  // namespace clasp
