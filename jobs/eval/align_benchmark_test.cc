// The aligner's accuracy and calibration on the reference benchmark file
// (speed is measured by `fleetcal bench align`, not asserted).
#include "jobs/eval/align_benchmark.h"

#include <gtest/gtest.h>

#include "tests/testdata.h"

namespace fleetcal::eval {
namespace {

TEST(AlignBenchmarkTest, ReferenceFileMeetsAccuracyAndCalibrationCriteria) {
  auto bench = align::LoadAlignBenchmark(testdata::Dust3rReferenceDir() + "ga_64x48.safetensors");
  ASSERT_TRUE(bench.ok()) << bench.status();
  auto official = EvaluateOfficial(*bench);
  ASSERT_TRUE(official.ok() && official->present);
  align::AlignOptions plain_opt;
  plain_opt.robust = false;
  auto plain = EvaluateAligner(*bench, plain_opt);
  ASSERT_TRUE(plain.ok()) << plain.status();
  auto robust = EvaluateAligner(*bench, align::AlignOptions());
  ASSERT_TRUE(robust.ok()) << robust.status();
  // Plain at least as accurate as the official aligner (5 % tolerance).
  EXPECT_LE(plain->ate_m, 1.05 * official->ate_m);
  EXPECT_LE(plain->afe_pct, 1.05 * official->afe_pct);
  // Robust no worse than plain by more than 10 % in ATE.
  EXPECT_LE(robust->ate_m, 1.10 * plain->ate_m);
  // Calibration: weights separate outliers far better than raw confidence.
  EXPECT_GE(robust->auc_calibrated, 0.97);
  EXPECT_LT(robust->auc_raw, robust->auc_calibrated);
  // Pseudo-labels at the default cutoff: >= 25 % of pixels, <= 0.5 % outliers.
  EXPECT_GE(robust->pseudo_coverage, 0.25);
  EXPECT_LE(robust->pseudo_outlier_frac, 0.005);
}

}  // namespace
}  // namespace fleetcal::eval
