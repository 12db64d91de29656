#include "tools/nightly_report.h"

#include <gtest/gtest.h>

namespace fleetcal::tools {
namespace {

NightlySnapshot Snap(const std::string& run, double ate_a, double ate_b) {
  NightlySnapshot s;
  s.run = run;
  s.scenes.push_back({"a", {{"ate_m", 0.5}, {"afe_pct", 5}}, {{"ate_m", ate_a}, {"afe_pct", 2}}, {}, {}});
  s.scenes.push_back({"b", {{"ate_m", 0.5}, {"afe_pct", 5}}, {{"ate_m", ate_b}, {"afe_pct", 2}}, {{0, 0}, {1, 1}}, {{0, 0}, {1, 1.1}}});
  return s;
}

TEST(NightlyReportTest, FlagsOnlyChangesBeyondBothThresholds) {
  NightlySnapshot prev = Snap("n1", 0.20, 0.050);
  // a: +0.05 m and +25 %: regression. b: +0.004 m (+8 %): below both thresholds.
  NightlySnapshot cur = Snap("n2", 0.25, 0.054);
  auto f = FindRegressions(cur, &prev, {});
  ASSERT_EQ(f.size(), 1u);
  EXPECT_EQ(f[0].scene, "a");
  EXPECT_EQ(f[0].metric, "ate_m");
  EXPECT_EQ(f[0].versus, "last_nightly");
  // +1.5 cm on 0.5 m is only 3 %: not a regression.
  EXPECT_TRUE(FindRegressions(Snap("n3", 0.215, 0.05), &prev, {}).empty());
  EXPECT_TRUE(FindRegressions(prev, &prev, {}).empty());
}

TEST(NightlyReportTest, FlagsCalibrationWorseThanPretrained) {
  NightlySnapshot cur = Snap("n1", 0.9, 0.1);
  auto f = FindRegressions(cur, nullptr, {});
  ASSERT_EQ(f.size(), 1u);
  EXPECT_EQ(f[0].versus, "pretrained");
  RegressionThresholds t;
  t.versus_pretrained = false;
  EXPECT_TRUE(FindRegressions(cur, nullptr, t).empty());
}

TEST(NightlyReportTest, HtmlNamesRegressionsAndEscapes) {
  NightlySnapshot prev = Snap("n1", 0.2, 0.05);
  NightlySnapshot cur = Snap("n<2>", 0.3, 0.05);
  auto f = FindRegressions(cur, &prev, {});
  std::string html = RenderNightlyHtml(cur, &prev, {prev}, f);
  EXPECT_NE(html.find("1 regression(s)"), std::string::npos);
  EXPECT_NE(html.find("n&lt;2&gt;"), std::string::npos);
  EXPECT_EQ(html.find("n<2>"), std::string::npos);
  EXPECT_NE(html.find("<svg"), std::string::npos);
  auto j = NightlySummaryJson(cur, &prev, f);
  EXPECT_TRUE(j["regression"].get<bool>());
  EXPECT_EQ(j["findings"][0]["scene"], "a");
}

}  // namespace
}  // namespace fleetcal::tools
