#include "common/status.h"

#include <gtest/gtest.h>

namespace fleetcal {
namespace {

StatusOr<int> Half(int x) {
  if (x % 2) return InvalidArgument("odd " + std::to_string(x));
  return x / 2;
}

Status UseHalf(int x, int* out) {
  ASSIGN_OR_RETURN(*out, Half(x));
  RETURN_IF_ERROR(x > 100 ? OutOfRange("too big") : Status::Ok());
  return Status::Ok();
}

TEST(StatusTest, PropagatesErrorsAndValues) {
  int v = 0;
  EXPECT_TRUE(UseHalf(8, &v).ok());
  EXPECT_EQ(v, 4);
  Status s = UseHalf(7, &v);
  EXPECT_EQ(s.code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(s.ToString(), "INVALID_ARGUMENT: odd 7");
  EXPECT_EQ(UseHalf(200, &v).code(), StatusCode::kOutOfRange);
}

TEST(StatusTest, RetryableOnlyForTransientCodes) {
  EXPECT_TRUE(Unavailable("worker lost").retryable());
  EXPECT_TRUE(ResourceExhausted("oom").retryable());
  EXPECT_FALSE(InvalidArgument("bad segment").retryable());
  EXPECT_FALSE(DataLoss("corrupt").retryable());
  EXPECT_EQ(NotFound("x").WithContext("segment s1").message(), "segment s1: x");
}

}  // namespace
}  // namespace fleetcal
