// The web page's views in headless Chromium against real processes on
// loopback: the evaluate job's point cloud drawn with WebGL (software GL),
// the index page following new runs in place, and the compare page of two
// runs with a planted regression.
#include "tests/web_test_fixture.h"

namespace fleetcal {
namespace {

// Counts of the WebGL canvas's pixels, read back through a 2D canvas: those
// unlike the viewer's background, the red of the test street's left wall,
// the orange of the frusta, and whether the image equals a blank canvas's.
const char kCloudPixels[] = R"JS(
(function () {
  var c = document.getElementById("cloud");
  if (!c || c.dataset.state !== "drawn") return null;
  var copy = document.createElement("canvas");
  copy.width = c.width; copy.height = c.height;
  var g = copy.getContext("2d");
  g.drawImage(c, 0, 0);
  var px = g.getImageData(0, 0, c.width, c.height).data, other = 0, red = 0, orange = 0;
  for (var i = 0; i < px.length; i += 4) {
    var r = px[i], gr = px[i + 1], b = px[i + 2];
    if (Math.abs(r - 33) + Math.abs(gr - 36) + Math.abs(b - 41) > 6) ++other;
    if (r > 190 && gr < 80 && b < 80) ++red;
    if (r > 230 && gr > 130 && gr < 190 && b < 60) ++orange;
  }
  var blank = document.createElement("canvas");
  blank.width = c.width; blank.height = c.height;
  return JSON.stringify({other: other, red: red, orange: orange, total: px.length / 4,
                         blank: c.toDataURL() === blank.toDataURL(),
                         count: document.getElementById("cloud-count").textContent});
})()
)JS";

TEST_F(WebTest, PointCloudIsDrawnWithWebGLFromABoundedSubsample) {
  const std::string chromium = FindChromium();
  if (chromium.empty()) GTEST_SKIP() << "chromium not installed";
  StartScheduler();
  StartWorker("web-wa", 2);
  constexpr int kFrames = 12, kPoints = 30000;
  const std::string run = Submit(1, {{"sleep_ms", 200}, {"trajectory_frames", kFrames}, {"cloud_points", kPoints}});
  ASSERT_FALSE(run.empty());
  json done = WaitRun(run, 60);
  ASSERT_EQ(done["state"], "succeeded") << done.dump();
  std::string eval_job;
  for (const auto& j : done["jobs"]) {
    if (j["id"].get<std::string>().find(".e") != std::string::npos) eval_job = j["id"];
  }
  ASSERT_FALSE(eval_job.empty()) << done.dump();

  // The endpoint never sends more than asked, spreads what it sends over the
  // whole file, and refuses a bound it does not allow, naming it.
  int code = 0;
  json few = json::parse(HttpGet("/api/jobs/" + eval_job + "/cloud?max_points=500", &code), nullptr, false);
  ASSERT_EQ(code, 200) << few.dump();
  EXPECT_EQ(few["points_total"], kPoints);
  EXPECT_EQ(few["points_shown"], 500);
  EXPECT_EQ(few["positions"].size(), 3u * 500);
  EXPECT_EQ(few["colors"].size(), 3u * 500);
  EXPECT_EQ(few["cameras"].size(), static_cast<size_t>(kFrames));
  // The street's three surfaces (grey, red, green) all keep their points.
  std::map<int, int> by_red;
  for (size_t k = 0; k < few["colors"].size(); k += 3) ++by_red[few["colors"][k].get<int>()];
  EXPECT_GT(by_red[128], 100);
  EXPECT_GT(by_red[220], 100);
  EXPECT_GT(by_red[40], 100);
  json all = json::parse(HttpGet("/api/jobs/" + eval_job + "/cloud?max_points=200000"), nullptr, false);
  EXPECT_EQ(all["points_shown"], kPoints);
  for (const char* bad : {"0", "-5", "many", "200001"}) {
    const std::string body = HttpGet("/api/jobs/" + eval_job + "/cloud?max_points=" + bad, &code);
    EXPECT_EQ(code, 400) << bad;
    EXPECT_NE(body.find("max_points"), std::string::npos) << body;
  }
  HttpGet("/api/jobs/" + done["jobs"][0]["id"].get<std::string>() + "/cloud", &code);  // the calibrate job
  EXPECT_EQ(code, 404);

  // The scene page draws it: the canvas is no longer blank, shows the
  // street's colours and the frusta, and says how many points it holds.
  testing::CdpBrowser browser;
  const std::string session = OpenPage(&browser, chromium, "/scenes/seg0");
  ASSERT_FALSE(session.empty()) << "the page did not load; see " << dir_ / "cdp.log";
  json pixels = WaitForValue(browser, session, kCloudPixels, 60'000);
  ASSERT_TRUE(pixels.is_string()) << "never drawn: "
                                  << browser.Evaluate(session, "document.getElementById('cloud-count').textContent");
  const json p = json::parse(pixels.get<std::string>());
  EXPECT_FALSE(p["blank"].get<bool>()) << p.dump();
  EXPECT_GT(p["other"].get<int>(), 2000) << p.dump();
  EXPECT_GT(p["red"].get<int>(), 50) << p.dump();
  EXPECT_GT(p["orange"].get<int>(), 50) << p.dump();
  EXPECT_EQ(p["count"], std::to_string(kPoints) + " of " + std::to_string(kPoints) + " points shown, " +
                            std::to_string(kFrames) + " cameras") << p.dump();
  // Scripts off, the section is the PLY's download link.
  const std::string html = HttpGet("/scenes/seg0");
  EXPECT_NE(html.find("id=\"cloud-ply\""), std::string::npos);
  EXPECT_NE(HttpGet("/jobs/" + eval_job).find("id=\"cloud\""), std::string::npos);
}

// The index page follows the scheduler in place: a run submitted while the
// page is open gets its row, and the counts of a running run change, in the
// same document (a marker set in it survives).
TEST_F(WebTest, IndexPageShowsNewRunsAndCountsWithoutANavigation) {
  const std::string chromium = FindChromium();
  if (chromium.empty()) GTEST_SKIP() << "chromium not installed";
  StartScheduler();
  StartWorker("web-wa", 1);
  const std::string first = Submit(2, {{"sleep_ms", 1500}});
  ASSERT_FALSE(first.empty());
  const std::string html = HttpGet("/");
  EXPECT_NE(html.find("<noscript><meta http-equiv=\"refresh\""), std::string::npos) << html;
  EXPECT_NE(html.find("data-run=\"" + first + "\""), std::string::npos);

  testing::CdpBrowser browser;
  const std::string session = OpenPage(&browser, chromium, "/");
  ASSERT_FALSE(session.empty()) << "the page did not load; see " << dir_ / "cdp.log";
  const auto counts_of = [](const std::string& run) {
    return "(function () { var r = document.querySelector('tr.run[data-run=\"" + run +
           "\"] td.counts'); return r ? r.textContent : null; })()";
  };
  const json before = browser.Evaluate(session, "window.fleetcalMarker = 1, " + counts_of(first));
  ASSERT_TRUE(before.is_string());
  const std::string second = Submit(1, {{"sleep_ms", 100}}, "web-test-2");
  ASSERT_FALSE(second.empty());
  const json row = WaitForValue(browser, session, counts_of(second));
  ASSERT_TRUE(row.is_string()) << "the new run's row never appeared";
  const json changed = WaitForValue(browser, session, "(" + counts_of(first) + " !== " + before.dump() + ")");
  EXPECT_EQ(changed, true) << "the first run's counts never changed from " << before;
  EXPECT_EQ(browser.Evaluate(session, "window.fleetcalMarker || 0"), 1) << "the page was reloaded";
  // Newest first, as the server renders it.
  EXPECT_EQ(browser.Evaluate(session, "document.querySelector('#run-rows tr.run').dataset.run"), second);
  EXPECT_EQ(WaitRun(first, 60)["state"], "succeeded");
}

// Two runs, the second with a planted regression of one scene's calibrated
// ATE and one scene more: the compare page names that scene and metric, draws
// its bar in red, lists the extra scene, and agrees with its JSON.
TEST_F(WebTest, ComparePageNamesTheRegressedSceneAndMetric) {
  const std::string chromium = FindChromium();
  if (chromium.empty()) GTEST_SKIP() << "chromium not installed";
  StartScheduler();
  StartWorker("web-wa", 2);
  const std::string a = Submit(2, {{"sleep_ms", 100}, {"trajectory_frames", 6}});
  ASSERT_EQ(WaitRun(a, 60)["state"], "succeeded");
  const std::string b = Submit(3, {{"sleep_ms", 100}, {"trajectory_frames", 6}, {"regress_scene", "seg1"}});
  ASSERT_EQ(WaitRun(b, 60)["state"], "succeeded");

  int code = 0;
  json c = json::parse(HttpGet("/api/compare?a=" + a + "&b=" + b, &code), nullptr, false);
  ASSERT_EQ(code, 200) << c.dump();
  EXPECT_FALSE(c["passes"].get<bool>());
  EXPECT_EQ(c["only_in_b"], json::array({"seg2"}));
  std::vector<std::string> failing;
  for (const auto& r : c["metrics"]) {
    if (!r["passes"].get<bool>()) failing.push_back(r["scene"].get<std::string>() + "/" + r["variant"].get<std::string>() + "/" + r["metric"].get<std::string>());
  }
  EXPECT_EQ(failing, std::vector<std::string>{"seg1/calibrated/ate_m"});

  std::string dom;
  ASSERT_EQ(Chromium(chromium, "--dump-dom", "http://127.0.0.1:" + std::to_string(http_port_) + "/compare?a=" + a + "&b=" + b, &dom), 0) << dom;
  const size_t row = dom.find("data-scene=\"seg1\" data-variant=\"calibrated\" data-metric=\"ate_m\"");
  ASSERT_NE(row, std::string::npos) << dom;
  EXPECT_NE(dom.rfind("<tr class=\"metric regression\"", row), std::string::npos);
  EXPECT_NE(dom.substr(row, dom.find("</tr>", row) - row).find("REGRESSION"), std::string::npos);
  // The same metric of the scene that did not regress passes.
  const size_t ok_row = dom.find("data-scene=\"seg0\" data-variant=\"calibrated\" data-metric=\"ate_m\"");
  ASSERT_NE(ok_row, std::string::npos);
  EXPECT_EQ(dom.rfind("<tr class=\"metric\"", ok_row), dom.rfind("<tr ", ok_row));
  // The bar of the regressed scene in the ATE chart: red, to the right of the zero line.
  const size_t chart = dom.find("class=\"delta-bars\" data-metric=\"ate_m\"");
  ASSERT_NE(chart, std::string::npos) << dom;
  const size_t bar = dom.find("data-scene=\"seg1\" data-variant=\"calibrated\" data-passes=\"false\"", chart);
  ASSERT_NE(bar, std::string::npos) << dom.substr(chart, 3000);
  EXPECT_NE(dom.substr(bar, 300).find("fill=\"#d33\""), std::string::npos);
  EXPECT_NE(dom.find("id=\"only-in-b\""), std::string::npos);
  EXPECT_NE(dom.find("1 metric(s) regress from A to B"), std::string::npos);
  // The index offers the comparison; a missing run is named.
  EXPECT_NE(HttpGet("/").find("id=\"compare-form\""), std::string::npos);
  const std::string missing = HttpGet("/compare?a=" + a, &code);
  EXPECT_EQ(code, 400);
  EXPECT_NE(missing.find("query parameter &#39;b&#39;"), std::string::npos) << missing;
  HttpGet("/api/compare?a=" + a + "&b=no-such-run", &code);
  EXPECT_EQ(code, 404);
}

}  // namespace
}  // namespace fleetcal
