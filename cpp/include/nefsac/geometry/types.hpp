// Basic fixed-size types shared by every layer.
#pragma once
#include <Eigen/Core>
#include <Eigen/Dense>
#include <cstdint>
#include <vector>

namespace nefsac {
using Vec2 = Eigen::Vector2d;
using Vec3 = Eigen::Vector3d;
using Mat3 = Eigen::Matrix3d;
using Mat34 = Eigen::Matrix<double, 3, 4>;

// A calibrated relative pose: x2 = R * x1 + t (camera-1 coordinates to camera-2 coordinates).
struct Pose {
  Mat3 R = Mat3::Identity();
  Vec3 t = Vec3::Zero();
};
}  // namespace nefsac
