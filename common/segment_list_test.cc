#include "common/segment_list.h"

#include <gtest/gtest.h>

namespace fleetcal {
namespace {

TEST(SegmentListTest, ParsesPathsIdsCommentsAndBlankLines) {
  auto r = ParseSegmentList(
      "# night drive\n"
      "\n"
      "/data/seg_a\n"
      "scene-b\t/data/other/seg_b   # the rainy one\n"
      "   \t  \n"
      "rel/seg_c/\r\n",
      "/base");
  ASSERT_TRUE(r.ok()) << r.status();
  ASSERT_EQ(r->size(), 3u);
  EXPECT_EQ((*r)[0].scene, "seg_a");
  EXPECT_EQ((*r)[0].path, "/data/seg_a");
  EXPECT_EQ((*r)[0].line, 3);
  EXPECT_EQ((*r)[1].scene, "scene-b");
  EXPECT_EQ((*r)[1].path, "/data/other/seg_b");
  EXPECT_EQ((*r)[1].line, 4);
  EXPECT_EQ((*r)[2].scene, "seg_c");
  EXPECT_EQ((*r)[2].path, "/base/rel/seg_c");
  EXPECT_EQ((*r)[2].line, 6);
}

TEST(SegmentListTest, BadLinesNameTheirLineNumber) {
  struct Case {
    const char* text;
    const char* line;
  } cases[] = {
      {"/a\n\t/b\n", "line 2"},             // empty scene id
      {"/a\n/b\nx\t\n", "line 3"},           // empty path
      {"a\t/a\tb\n", "line 1"},              // two tabs
      {"/data/a\n/other/a\n", "line 2"},     // duplicate scene id
      {"/a\nbad id\t/b\n", "line 2"},        // space in the id
  };
  for (const auto& c : cases) {
    auto r = ParseSegmentList(c.text);
    ASSERT_FALSE(r.ok()) << c.text;
    EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument);
    EXPECT_NE(r.status().message().find(c.line), std::string::npos) << r.status();
  }
}

TEST(SegmentListTest, EmptyListIsAnError) {
  EXPECT_FALSE(ParseSegmentList("# nothing\n\n").ok());
  EXPECT_FALSE(ParseSegmentList("").ok());
}

TEST(SegmentListTest, MissingFileIsAnError) {
  EXPECT_FALSE(ReadSegmentList("/nonexistent/list.txt").ok());
}

}  // namespace
}  // namespace fleetcal
