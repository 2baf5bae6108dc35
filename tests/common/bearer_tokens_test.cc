// The pure parts of bearer-token auth: the token file format, the header value, and the
// constant-time comparison.

#include "services/common/auth/bearer_tokens.h"

#include <unistd.h>

#include <fstream>

#include "absl/strings/str_cat.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace clasp::auth {
namespace {

using ::testing::ElementsAre;
using ::testing::HasSubstr;
using ::testing::Not;

constexpr char kTokenA[] = "0123456789abcdefXYZ+/=";
constexpr char kTokenB[] = "another-token-of-enough-length";

TEST(ParseTokenFileTest, SkipsCommentsAndBlankLinesAndTrimsSpaces) {
  const std::string file =
      absl::StrCat("# operators\n\n  ", kTokenA, "  \r\n\t# old\n", kTokenB, "\n   \n");
  absl::StatusOr<std::vector<std::string>> tokens = ParseTokenFile(file, "t.txt");
  ASSERT_TRUE(tokens.ok()) << tokens.status();
  EXPECT_THAT(*tokens, ElementsAre(kTokenA, kTokenB));
}

TEST(ParseTokenFileTest, RejectsAFileWithoutTokens) {
  absl::StatusOr<std::vector<std::string>> tokens = ParseTokenFile("# none\n\n", "t.txt");
  EXPECT_EQ(tokens.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(tokens.status().message(), HasSubstr("t.txt: no token"));
}

TEST(ParseTokenFileTest, NamesTheLineButNeverQuotesIt) {
  const std::string secret_with_space = "first-half-of-secret second-half";
  absl::StatusOr<std::vector<std::string>> tokens =
      ParseTokenFile(absl::StrCat(kTokenA, "\n", secret_with_space, "\n"), "t.txt");
  EXPECT_EQ(tokens.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(tokens.status().message(), HasSubstr("t.txt:2:"));
  EXPECT_THAT(tokens.status().message(), Not(HasSubstr("secret")));

  absl::StatusOr<std::vector<std::string>> short_token = ParseTokenFile("short-secret\n", "t");
  EXPECT_EQ(short_token.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(short_token.status().message(), HasSubstr("t:1: a token must be 16 to 4096"));
  EXPECT_THAT(short_token.status().message(), Not(HasSubstr("short-secret")));
}

TEST(ReadTokenFileTest, ReadsAFileAndNamesAMissingOne) {
  const std::string path = absl::StrCat(::testing::TempDir(), "/tokens-", getpid());
  std::ofstream(path) << "# one\n" << kTokenA << "\n";
  absl::StatusOr<std::vector<std::string>> tokens = ReadTokenFile(path);
  ASSERT_TRUE(tokens.ok()) << tokens.status();
  EXPECT_THAT(*tokens, ElementsAre(kTokenA));
  std::remove(path.c_str());

  absl::StatusOr<std::vector<std::string>> missing = ReadTokenFile(path);
  EXPECT_EQ(missing.status().code(), absl::StatusCode::kNotFound);
  EXPECT_THAT(missing.status().message(), HasSubstr(path));
}

TEST(ParseBearerHeaderTest, AcceptsBearerCaseInsensitively) {
  // The token views into the header value, which must outlive it.
  const std::string header_a = absl::StrCat("Bearer ", kTokenA);
  absl::StatusOr<absl::string_view> token = ParseBearerHeader(header_a);
  ASSERT_TRUE(token.ok());
  EXPECT_EQ(*token, kTokenA);
  const std::string header_b = absl::StrCat("bEARER   ", kTokenB);
  token = ParseBearerHeader(header_b);
  ASSERT_TRUE(token.ok());
  EXPECT_EQ(*token, kTokenB);
}

TEST(ParseBearerHeaderTest, RejectsOtherFormsWithoutEchoingThem) {
  for (const std::string& value :
       {std::string(""), std::string("Bearer"), std::string("Bearer "),
        std::string("Basic dXNlcjpwYXNz"), std::string("Bearer two words"), absl::StrCat(kTokenA),
        absl::StrCat("Bearer ", kTokenA, "\t")}) {
    absl::StatusOr<absl::string_view> token = ParseBearerHeader(value);
    EXPECT_EQ(token.status().code(), absl::StatusCode::kInvalidArgument) << value;
    EXPECT_THAT(token.status().message(), HasSubstr("expected 'Bearer <token>'"));
    // (The short ones are part of the message itself.)
    if (value.size() > 8) {
      EXPECT_THAT(token.status().message(), Not(HasSubstr(value)));
    }
  }
}

TEST(ConstantTimeEqualsTest, ComparesWholeStrings) {
  EXPECT_TRUE(ConstantTimeEquals("", ""));
  EXPECT_TRUE(ConstantTimeEquals(kTokenA, kTokenA));
  EXPECT_FALSE(ConstantTimeEquals(kTokenA, kTokenB));
  // A prefix, a longer string, one differing byte at either end, an embedded NUL.
  EXPECT_FALSE(ConstantTimeEquals("abcdef", "abcde"));
  EXPECT_FALSE(ConstantTimeEquals("abcde", "abcdef"));
  EXPECT_FALSE(ConstantTimeEquals("xbcdef", "abcdef"));
  EXPECT_FALSE(ConstantTimeEquals("abcdex", "abcdef"));
  EXPECT_FALSE(ConstantTimeEquals(absl::string_view("ab\0d", 4), absl::string_view("ab\0c", 4)));
  EXPECT_FALSE(ConstantTimeEquals("", "a"));
}

TEST(TokenSetTest, ContainsOnlyItsTokens) {
  const TokenSet set({kTokenA, kTokenB});
  EXPECT_TRUE(set.Contains(kTokenA));
  EXPECT_TRUE(set.Contains(kTokenB));
  EXPECT_FALSE(set.Contains(""));
  EXPECT_FALSE(set.Contains(absl::string_view(kTokenA).substr(1)));
  EXPECT_FALSE(TokenSet({}).Contains(kTokenA));
  EXPECT_TRUE(TokenSet({}).empty());
}

}  // namespace
}  // namespace clasp::auth
