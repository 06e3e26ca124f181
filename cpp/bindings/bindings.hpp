// Each binding file registers one part of the Python API on the module nefsac._core.
#pragma once
#include <nanobind/nanobind.h>

namespace nb = nanobind;
void bind_estimators(nb::module_& m);  // bind_estimators.cpp: estimate_essential/_fundamental (+ batch)
void bind_filter(nb::module_& m);      // bind_filter.cpp: native NeFSAC network (SampleFilter backend)
void bind_labels(nb::module_& m);      // bind_labels.cpp: batched minimal-sample labelling for training
void bind_cpu(nb::module_& m);         // bind_cpu.cpp: cpu_info (kernel levels)
void bind_pose(nb::module_& m);        // bind_pose.cpp: pose_from_essential (cheirality, no OpenCV)
void bind_homography(nb::module_& m);  // bind_homography.cpp: estimate_homography (+ batch)
