#include "nefsac/geometry/motion.hpp"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <utility>
#include <vector>

#include <Eigen/SVD>

#include "nefsac/geometry/epipolar.hpp"

namespace nefsac {

bool shows_no_motion(const MaskedPoints& pts, double threshold, const Mat3* E, const Mat3& K1, const Mat3& K2,
                     const Vec3* r1, const Vec3* r2, int nr_in) {
  std::vector<Mat3> Hs{Mat3::Identity()};
  size_t fitted = 0;  // index in Hs of the rotation fitted to the inliers (0: none)
  Mat3 Rs[4];
  Vec3 ts[4];
  if (E && decompose_essential(*E, Rs, ts))
    for (const Mat3& R : Rs) Hs.push_back(K2 * R * K1.inverse());
  if (E) {
    const size_t nr = size_t(nr_in);
    std::vector<int> use(nr);
    std::iota(use.begin(), use.end(), 0);
    std::vector<std::pair<double, int>> err;
    err.reserve(nr);
    Mat3 R = Mat3::Identity();
    for (int round = 0; round < 3 && !use.empty(); ++round) {
      Mat3 C = Mat3::Zero();
      for (int k : use) C += r2[size_t(k)] * r1[size_t(k)].transpose();
      const Eigen::JacobiSVD<Mat3> svd(C, Eigen::ComputeFullU | Eigen::ComputeFullV);
      Mat3 D = Mat3::Identity();
      if ((svd.matrixU() * svd.matrixV().transpose()).determinant() < 0.0) D(2, 2) = -1.0;
      R = svd.matrixU() * D * svd.matrixV().transpose();
      const size_t half = std::max<size_t>(3, nr / 2);
      if (round == 2 || half >= nr) break;
      err.clear();
      for (size_t k = 0; k < nr; ++k) err.emplace_back((r2[k] - R * r1[k]).squaredNorm(), int(k));
      std::nth_element(err.begin(), err.begin() + long(half), err.end());
      use.clear();
      for (size_t k = 0; k < half; ++k) use.push_back(err[k].second);
    }
    if (R.allFinite()) { fitted = Hs.size(); Hs.push_back(K2 * R * K1.inverse()); }
  }
  std::vector<double> parallax;
  for (size_t h = 0; h < Hs.size(); ++h) {
    const Mat3& H = Hs[h];
    parallax.clear();
    for (int i = 0; i < pts.n; ++i)
      if (pts.inliers[i])
        parallax.push_back(std::sqrt(homography_transfer_sq(H, pts.x1[i], pts.y1[i], pts.x2[i], pts.y2[i])));
    if (parallax.empty()) break;
    std::nth_element(parallax.begin(), parallax.begin() + parallax.size() / 2, parallax.end());
    const double tol = h == 0 ? threshold : h == fitted ? 1.25 * threshold : 2.0 * threshold;
    if (parallax[parallax.size() / 2] < tol) return true;
  }
  return false;
}

}  // namespace nefsac
