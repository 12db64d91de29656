// TUM RGB-D sequences (https://cvg.cit.tum.de/data/datasets/rgbd-dataset) read
// as segments: rgb.txt, depth.txt and groundtruth.txt ("timestamp filename" and
// "timestamp tx ty tz qx qy qz qw" lines, '#' comments), associated by nearest
// timestamp as the TUM tools' associate.py does.
#pragma once

#include <string>
#include <utility>
#include <vector>

#include "jobs/data/segment.h"

namespace fleetcal::data {

// The published calibrated intrinsics of the Kinects behind fr1, fr2, fr3
// (from the dataset's camera page), chosen from "freiburg1"/"fr1"... in the
// folder name; the ROS default (525, 525, 319.5, 239.5) otherwise.
Intrinsics TumIntrinsicsForFolder(const std::string& dir);

// associate.py: all pairs with |a - b| < max_difference, taken greedily in
// order of increasing difference, each timestamp used once; returned as index
// pairs sorted by the first timestamp.
std::vector<std::pair<size_t, size_t>> AssociateTimestamps(const std::vector<double>& a,
                                                           const std::vector<double>& b,
                                                           double max_difference = 0.02);

// The sequence as a segment: one frame per rgb image that has a depth image
// within 0.02 s and, when groundtruth.txt exists, a pose within 0.02 s (others
// are dropped, as the TUM evaluation does). Depth scale 1/5000 m. Poses are the
// ground truth camera-to-world (the optical centre in OpenCV axes).
StatusOr<Segment> ReadTumSegment(const std::string& dir, const ReadOptions& options = {});

}  // namespace fleetcal::data
