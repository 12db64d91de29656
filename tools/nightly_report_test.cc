#include "tools/nightly_report.h"

#include <map>
#include <regex>
#include <set>

#include <gtest/gtest.h>

#include "scheduler/trajectory_view.h"
#include "tools/nightly_promotion.h"
#include "tools/run_comparison.h"

namespace fleetcal::tools {
namespace {

NightlySnapshot Snap(const std::string& run, double ate_a, double ate_b) {
  NightlySnapshot s;
  s.run = run;
  s.scenes.push_back({"a", {{"ate_m", 0.5}, {"afe_pct", 5}}, {{"ate_m", ate_a}, {"afe_pct", 2}}, nullptr});
  s.scenes.push_back({"b", {{"ate_m", 0.5}, {"afe_pct", 5}}, {{"ate_m", ate_b}, {"afe_pct", 2}}, nullptr});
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
  // The pairwise point error: +0.05 (+25 %) counts, +0.015 (+7.5 %) does not.
  NightlySnapshot p0 = prev, p1 = prev, p2 = prev;
  p0.scenes[1].calibrated["point_err"] = 0.20;
  p1.scenes[1].calibrated["point_err"] = 0.25;
  p2.scenes[1].calibrated["point_err"] = 0.215;
  auto g = FindRegressions(p1, &p0, {});
  ASSERT_EQ(g.size(), 1u);
  EXPECT_EQ(g[0].scene, "b");
  EXPECT_EQ(g[0].metric, "point_err");
  EXPECT_TRUE(FindRegressions(p2, &p0, {}).empty());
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

TEST(NightlyReportTest, ReferenceIsTheLastNightlyThatPassed) {
  RegressionThresholds t;
  t.versus_pretrained = false;
  EXPECT_EQ(ReferenceNightly({}, t), -1);
  NightlySnapshot good = Snap("n1", 0.20, 0.05);
  NightlySnapshot same = Snap("n2", 0.20, 0.05);
  NightlySnapshot bad = Snap("n3", 0.40, 0.05);   // a: +0.2 m against n2
  NightlySnapshot worse = Snap("n4", 0.40, 0.05); // equal to n3, still worse than n2
  NightlySnapshot fixed = Snap("n5", 0.21, 0.05); // back within the thresholds of n2
  EXPECT_EQ(ReferenceNightly({good}, t), 0);
  EXPECT_EQ(ReferenceNightly({good, same}, t), 1);
  // A nightly that regressed is not the reference, nor is the one after it
  // that only repeats the regression: the next run is held against n2.
  EXPECT_EQ(ReferenceNightly({good, same, bad}, t), 1);
  EXPECT_EQ(ReferenceNightly({good, same, bad, worse}, t), 1);
  EXPECT_EQ(FindRegressions(worse, &same, t).size(), 1u);
  EXPECT_EQ(ReferenceNightly({good, same, bad, worse, fixed}, t), 4);
  // The oldest known nightly passes (nothing to hold it against).
  EXPECT_EQ(ReferenceNightly({bad, good}, t), 1);
  EXPECT_EQ(ReferenceNightly({bad, worse}, t), 1);
  // n7 is within the thresholds of n6 (+7.5 %) but worse than the pretrained
  // model (0.57 vs 0.5, +14 %): it passes unless that comparison fails runs too.
  NightlySnapshot n6 = Snap("n6", 0.53, 0.05), n7 = Snap("n7", 0.57, 0.05);
  EXPECT_EQ(ReferenceNightly({n6, n7}, t), 1);
  t.versus_pretrained = true;
  EXPECT_EQ(ReferenceNightly({n6, n7}, t), 0);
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

// A TUM trajectory of `frames` poses along z, the estimate `scale` times the truth.
std::string Tum(int frames, double scale, double wobble) {
  std::string out;
  for (int k = 0; k < frames; ++k) {
    out += std::to_string(0.1 * k) + " " + std::to_string(scale * (0.5 * k * k * 0.01 + wobble * (k % 2))) +
           " 0 " + std::to_string(scale * 1.5 * k) + " 0 0 0 1\n";
  }
  return out;
}

// The report draws the scene page's trajectory view (the same SVG) for the
// scenes that regressed, and only for those.
TEST(NightlyReportTest, RegressedScenesGetTheScenePagesTrajectoryView) {
  NightlySnapshot prev = Snap("n1", 0.2, 0.05);
  NightlySnapshot cur = Snap("n2", 0.3, 0.05);  // scene a regresses
  constexpr int kFrames = 9;
  for (auto& sc : cur.scenes) {
    sc.trajectories = scheduler::web::TrajectoryViewOfTexts(
        "job-" + sc.scene, {{"trajectory_gt.txt", Tum(kFrames, 1, 0)},
                            {"trajectory_pretrained.txt", Tum(kFrames, 0.3, 0.4)},
                            {"trajectory_calibrated.txt", Tum(kFrames, 0.6, 0.1)}});
  }
  const std::string html = RenderNightlyHtml(cur, &prev, {prev}, FindRegressions(cur, &prev, {}));
  const std::string page_section = scheduler::web::RenderTrajectorySection(cur.scenes[0].trajectories, false);
  EXPECT_NE(html.find("data-scene='a'"), std::string::npos);
  EXPECT_EQ(html.find("data-scene='b'"), std::string::npos);
  EXPECT_NE(html.find(page_section), std::string::npos);
  EXPECT_EQ(html.find(scheduler::web::RenderTrajectorySection(cur.scenes[1].trajectories, false)), std::string::npos);
  size_t polylines = 0;
  for (size_t at = page_section.find("class=\"trajectory\""); at != std::string::npos;
       at = page_section.find("class=\"trajectory\"", at + 1)) {
    ++polylines;
  }
  EXPECT_EQ(polylines, 3u);  // truth, pretrained, calibrated
  EXPECT_NE(page_section.find("<code>job-a</code>"), std::string::npos);  // no link to a page the file cannot reach
  // No regression, no trajectories section.
  const std::string clean = RenderNightlyHtml(prev, nullptr, {}, {});
  EXPECT_EQ(clean.find("regressed-trajectory"), std::string::npos);
}

// A report draws one trajectory view per regressed scene: the views carry
// classes, not ids, so the page never repeats an id.
TEST(NightlyReportTest, TrajectoryViewsOfSeveralScenesRepeatNoId) {
  NightlySnapshot prev = Snap("n1", 0.2, 0.05);
  NightlySnapshot cur = Snap("n2", 0.3, 0.3);  // both scenes regress
  for (auto& sc : cur.scenes) {
    sc.trajectories = scheduler::web::TrajectoryViewOfTexts(
        "job-" + sc.scene, {{"trajectory_gt.txt", Tum(9, 1, 0)}, {"trajectory_calibrated.txt", Tum(9, 0.6, 0.1)}});
  }
  const std::string html = RenderNightlyHtml(cur, &prev, {prev}, FindRegressions(cur, &prev, {}));
  EXPECT_NE(html.find("data-scene='a'"), std::string::npos);
  EXPECT_NE(html.find("data-scene='b'"), std::string::npos);
  std::set<std::string> ids;
  const std::regex id_attr(R"re(\sid=['"]([^'"]*)['"])re");
  for (auto it = std::sregex_iterator(html.begin(), html.end(), id_attr); it != std::sregex_iterator(); ++it) {
    EXPECT_TRUE(ids.insert((*it)[1].str()).second) << "id repeated: " << (*it)[1].str();
  }
  size_t plans = 0;
  for (size_t at = html.find("trajectory-plan"); at != std::string::npos; at = html.find("trajectory-plan", at + 1))
    ++plans;
  EXPECT_EQ(plans, 2u);
}

// The promotion gate and the run comparison.
TEST(NightlyPromotionTest, OnlyScenesThatPassedEveryCheckArePromoted) {
  NightlySnapshot prev = Snap("n1", 0.20, 0.05);
  NightlySnapshot cur = Snap("n2", 0.25, 0.05);  // a regressed vs n1
  cur.scenes.push_back({"c", {{"ate_m", 0.1}}, {{"ate_m", 0.3}}, nullptr});  // worse than pretrained
  cur.scenes.push_back({"d", {{"ate_m", 0.1}}, {}, nullptr});  // never calibrated
  std::vector<Finding> findings = FindRegressions(cur, &prev, {});
  auto decisions = DecidePromotions(cur, findings, {"e"});
  ASSERT_EQ(decisions.size(), 5u);
  std::map<std::string, ScenePromotion> by;
  for (const auto& d : decisions) by[d.scene] = d;
  EXPECT_FALSE(by["a"].promote);
  EXPECT_NE(by["a"].reasons[0].find("last nightly"), std::string::npos) << by["a"].reasons[0];
  EXPECT_TRUE(by["b"].promote);
  EXPECT_TRUE(by["b"].reasons.empty());
  EXPECT_FALSE(by["c"].promote);
  EXPECT_NE(by["c"].reasons[0].find("pretrained"), std::string::npos);
  EXPECT_FALSE(by["d"].promote);
  EXPECT_FALSE(by["e"].promote);
  EXPECT_NE(by["e"].reasons[0].find("did not succeed"), std::string::npos);

  auto j = PromotionJson(decisions);
  EXPECT_EQ(j["promoted"], nlohmann::json::array({"b"}));
  EXPECT_EQ(j["held_back"].size(), 4u);
  EXPECT_EQ(j["held_back"][0]["scene"], "a");
  const std::string html = PromotionHtml(decisions);
  EXPECT_NE(html.find("<li>b: <span class='ok'>promoted</span>"), std::string::npos) << html;
  EXPECT_NE(html.find("<li>a: <b>held back</b>"), std::string::npos) << html;
}

TEST(RunComparisonTest, NamesTheRegressedSceneAndMetricAndTheScenesOfOneRun) {
  NightlySnapshot a = Snap("n1", 0.20, 0.05);
  NightlySnapshot b = Snap("n2", 0.25, 0.051);
  a.scenes.push_back({"only-a", {{"ate_m", 1}}, {}, nullptr});
  b.scenes.push_back({"only-b", {{"ate_m", 1}}, {}, nullptr});
  RunComparison c = CompareRuns(a, b, {});
  EXPECT_FALSE(c.passes());
  EXPECT_EQ(c.only_in_a, std::vector<std::string>{"only-a"});
  EXPECT_EQ(c.only_in_b, std::vector<std::string>{"only-b"});
  // 2 scenes x 2 variants x 2 metrics present (no point error).
  ASSERT_EQ(c.rows.size(), 8u);
  int failing = 0;
  for (const auto& r : c.rows) {
    if (r.passes) continue;
    ++failing;
    EXPECT_EQ(r.scene, "a");
    EXPECT_EQ(r.variant, "calibrated");
    EXPECT_EQ(r.metric, "ate_m");
    EXPECT_DOUBLE_EQ(r.a, 0.20);
    EXPECT_DOUBLE_EQ(r.b, 0.25);
    EXPECT_NEAR(r.delta, 0.05, 1e-12);
  }
  EXPECT_EQ(failing, 1);
  const std::string text = RunComparisonText(c);
  EXPECT_NE(text.find("REGRESSION a"), std::string::npos) << text;
  EXPECT_NE(text.find("only in A: only-a"), std::string::npos) << text;
  auto j = RunComparisonJson(c);
  EXPECT_FALSE(j["passes"].get<bool>());
  EXPECT_EQ(j["metrics"].size(), 8u);
  // Better is never a regression.
  EXPECT_TRUE(CompareRuns(b, a, {}).passes());
}

}  // namespace
}  // namespace fleetcal::tools
