// The regression tolerances as command-line options (nightly, compare).
#pragma once

#include <CLI/CLI.hpp>

#include "tools/nightly_report.h"

namespace fleetcal::tools {

inline void AddThresholdOptions(CLI::App* app, RegressionThresholds* t) {
  app->add_option("--rel", t->relative, "relative worsening that counts")->capture_default_str();
  app->add_option("--abs-ate", t->abs_ate_m, "absolute ATE worsening that counts (m)")
      ->capture_default_str();
  app->add_option("--abs-afe", t->abs_afe_pct, "absolute AFE worsening that counts (%)")
      ->capture_default_str();
  app->add_option("--abs-point", t->abs_point_err,
                  "absolute pairwise point error worsening that counts")
      ->capture_default_str();
}

}  // namespace fleetcal::tools
