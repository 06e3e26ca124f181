#include "nefsac/estimators/network_ranker.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <functional>
#include <limits>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include "nefsac/robust/data.hpp"

namespace nefsac {
namespace {
// The correspondence prior's predicted cost on the AVX2 core, for costs(): 0.42 ms for 1,000 points at C = 32,
// 6 blocks (its kernel measures 0.45-0.5 ms).
constexpr double kPriorSecondsPerMac = 3.0e-11;
constexpr double kPriorSecondsPerPoint = 5.0e-8;
bool same_floats(const std::vector<float>& a, const std::vector<float>& b) {
  return a.size() == b.size() && (a.empty() || std::memcmp(a.data(), b.data(), a.size() * sizeof(float)) == 0);
}
bool same_weights(const NetworkWeights& a, const NetworkWeights& b) {
  return a.sample_size == b.sample_size && a.width1 == b.width1 && a.width2 == b.width2 &&
         a.width_head == b.width_head && a.point_symmetric == b.point_symmetric &&
         std::memcmp(a.aggr, b.aggr, sizeof(a.aggr)) == 0 && same_floats(a.mlp1_w0, b.mlp1_w0) &&
         same_floats(a.mlp1_b0, b.mlp1_b0) && same_floats(a.mlp1_w1, b.mlp1_w1) && same_floats(a.mlp1_b1, b.mlp1_b1) &&
         same_floats(a.mlp2_w0, b.mlp2_w0) && same_floats(a.mlp2_b0, b.mlp2_b0) && same_floats(a.mlp2_w1, b.mlp2_w1) &&
         same_floats(a.mlp2_b1, b.mlp2_b1) && same_floats(a.fin_w0, b.fin_w0) && same_floats(a.fin_b0, b.fin_b0) &&
         same_floats(a.fin_w1, b.fin_w1) && same_floats(a.fin_b1, b.fin_b1);
}

// The prior cascade's own cost per sample (the log-weight sums of a sample's points, its key, the selection and
// the gather), on top of the network's share: on the AVX2 core (batches of 640 F samples of 1,000
// points, 32/16/16 network) 42-48 ns a sample at a share of 0.1 against 320 ns for the network alone.
constexpr double kCascadeSecondsPerSample = 1.2e-8;

class NetworkRanker final : public SampleRanker {
 public:
  NetworkRanker(const NetworkWeights& w, NetworkPrecision p, const std::vector<float>& points, int n)
      : scorer_(w, p), weights_(w), precision_(p) {
    set_points(points, n);
  }
  // Whether this ranker computes what a new one from (w, p) would: the same weights, bit for bit.
  bool same(const NetworkWeights& w, NetworkPrecision p) const { return p == precision_ && same_weights(w, weights_); }
  void set_points(const std::vector<float>& points, int n) {
    scorer_.set_points(points.data(), n);
    evaluated_ = 0;
    guided_batch_ = true;
  }
  int64_t samples_evaluated() const override { return evaluated_; }
  void begin_batch(BatchKind kind) override { guided_batch_ = kind == BatchKind::Guided; }
  // The correspondence prior (null: none) and its input, the points in the model's convention; its weights are
  // computed on the first point_weights() call, i.e. when the sampler first draws a guided batch: an estimate
  // whose filtered batches are never guided (E beyond scarcity) never pays for the prior (~0.5 ms per 1,000
  // points, E KITTI 06 hard: 3.41 -> 3.91 ms median when it ran in make()). `cascade`: the share of a guided
  // batch's samples the network scores (1: all).
  void set_prior(const PriorNetwork* prior, const std::vector<float>& points, int n, double cascade) {
    prior_ = prior;
    n_ = n;
    cascade_ = prior ? cascade : 1.0;
    point_weights_.clear();
    log_weights_.clear();
    if (prior_) prior_points_ = points;
  }
  // Kept as this thread's spare past the call, whose factory owns the prior: forget it.
  void clear_prior() {
    prior_ = nullptr;
    cascade_ = 1.0;
    point_weights_.clear();
    log_weights_.clear();
  }
  const double* point_weights() const override {
    if (!prior_) return nullptr;
    if (point_weights_.empty()) {
      // The prior's probabilities, squared, floored so that no correspondence's weight vanishes.
      std::vector<float> lg(static_cast<size_t>(n_));
      prior_->logits(prior_points_.data(), n_, lg.data());
      point_weights_.resize(size_t(n_));
      for (int i = 0; i < n_; ++i) {
        const double p = 1.0 / (1.0 + std::exp(-std::clamp(double(lg[size_t(i)]), -30.0, 30.0)));
        point_weights_[size_t(i)] = std::max(p * p, 1e-6);
      }
      if (cascade_ < 1.0) {  // the cascade's per-point keys, only where it runs
        log_weights_.resize(size_t(n_));
        for (int i = 0; i < n_; ++i) log_weights_[size_t(i)] = float(std::log(point_weights_[size_t(i)]));
      }
    }
    return point_weights_.data();
  }
  std::size_t bytes() const { return scorer_.memory_bytes(); }
  void score(const int* idx, int B, float* scores) override {
    static_assert(sizeof(int) == sizeof(int32_t), "indices are passed as int32");
    const int32_t* ix = reinterpret_cast<const int32_t*>(idx);
    const int top = cascade_ < 1.0 ? std::max(NetworkRankerFactory::kCascadeMin, int(std::ceil(cascade_ * B))) : B;
    // The cascade runs on guided batches (their sampler drew from the point weights, so they are computed).
    if (top >= B || !guided_batch_ || log_weights_.empty()) {
      scorer_.score_indices(ix, B, scores, nullptr);
      evaluated_ += B;
      return;
    }
    // The prior's ranking: (the sum of the points' log weights as monotone bits, then the complemented draw
    // index) as one 64-bit key, as RankedSampler ranks the network's scores; its top `top` go to the network.
    const int m = scorer_.sample_size();
    const float* lw = log_weights_.data();
    keys_.resize(size_t(B));
    for (int b = 0; b < B; ++b) {
      float v = 0.0f;
      for (int i = 0; i < m; ++i) v += lw[ix[size_t(b) * m + i]];
      uint32_t u;
      std::memcpy(&u, &v, 4);
      u = (u & 0x80000000u) ? ~u : (u | 0x80000000u);
      keys_[size_t(b)] = (uint64_t(u) << 32) | uint64_t(~uint32_t(b));
    }
    std::nth_element(keys_.begin(), keys_.begin() + (top - 1), keys_.end(), std::greater<uint64_t>());
    sel_.resize(size_t(top) * m);
    sel_scores_.resize(size_t(top));
    for (int j = 0; j < top; ++j) {
      const int b = int(~uint32_t(keys_[size_t(j)]));
      std::memcpy(&sel_[size_t(j) * m], ix + size_t(b) * m, sizeof(int32_t) * size_t(m));
    }
    scorer_.score_indices(sel_.data(), top, sel_scores_.data(), nullptr);
    evaluated_ += top;
    // The rest rank below every network score (the lowest float; ties by draw order in the sampler).
    std::fill(scores, scores + B, std::numeric_limits<float>::lowest());
    for (int j = 0; j < top; ++j) scores[int(~uint32_t(keys_[size_t(j)]))] = sel_scores_[size_t(j)];
  }

 private:
  NetworkScorer scorer_;
  NetworkWeights weights_;
  NetworkPrecision precision_;
  const PriorNetwork* prior_ = nullptr;  // owned by the factory, which outlives the ranker's use in a call
  int n_ = 0;
  std::vector<float> prior_points_;
  mutable std::vector<double> point_weights_;  // the prior's, once computed (empty: not yet)
  mutable std::vector<float> log_weights_;     // their logarithms (the cascade's per-point scores)
  double cascade_ = 1.0;                       // the share the network scores (1: all)
  std::vector<uint64_t> keys_;                 // cascade scratch: the prior's keys, the selected samples' indices
  std::vector<int32_t> sel_;                   // and their network scores (grown to the largest call, then kept)
  std::vector<float> sel_scores_;
  int64_t evaluated_ = 0;                      // samples the network scored since set_points
  bool guided_batch_ = true;                   // the batch being scored is a guided one (begin_batch)
};

// The last released ranker of this thread, kept for the next make() with the same weights and precision (the
// bindings build a factory per call, from the SampleFilter's weights): a new one costs its weights' layout and
// fresh scratch and point-cache pages, whose page faults were 2% of a filtered F run on 1,000 points (synthetic
// driving scenes at 0.3, paired). set_points recomputes the whole cache, so nothing carries over
// between calls (tests/test_threads.py).
thread_local std::unique_ptr<NetworkRanker> t_spare;
constexpr std::size_t kSpareMaxBytes = std::size_t(16) << 20;  // larger ones (huge point sets) are freed

// One image to [-1, 1]: x' = sx x + ox. With the image size, x' = 2 x / W - 1; without it, the points' bounding
// box [min, max] maps to [-1, 1] (a side under a pixel counts as one pixel), wherever the coordinates start.
void unit_scale(const double* x, const double* y, int n, int W, int H, double* sx, double* sy, double* ox,
                double* oy) {
  if (W > 0 && H > 0) {
    *sx = 2.0 / double(W); *sy = 2.0 / double(H);
    *ox = -1.0; *oy = -1.0;
    return;
  }
  const auto [x0, x1] = std::minmax_element(x, x + n);
  const auto [y0, y1] = std::minmax_element(y, y + n);
  const double w = std::max(*x1 - *x0, 1.0), h = std::max(*y1 - *y0, 1.0);
  *sx = 2.0 / w; *sy = 2.0 / h;
  *ox = -1.0 - *sx * *x0; *oy = -1.0 - *sy * *y0;
}
}  // namespace

NetworkRankerFactory::NetworkRankerFactory(std::shared_ptr<const NetworkWeights> weights, bool essential,
                                           FilterPrecision precision, std::shared_ptr<const PriorNetwork> prior,
                                           double cascade, double recommended)
    : weights_(std::move(weights)), essential_(essential),
      normalization_(essential ? InputNormalization::Camera : InputNormalization::ImageUnit), prior_(std::move(prior)) {
  if (!weights_) throw std::invalid_argument("filter: no weights");
  if (!(cascade >= 0.0 && cascade <= 1.0)) throw std::invalid_argument("filter_cascade must be in [0, 1]");
  if (!(cascade > 0.0) && recommended > 0.0 && recommended <= 1.0) cascade = recommended;
  if (cascade == 0.0) cascade = essential_ ? kDefaultCascadeE : kDefaultCascadeF;
  cascade_ = prior_ ? cascade : 1.0;
  if (prior_) {
    // kPriorSecondsPerMac per multiply-add (2 blocks C^2 + 4 C per point); run_robust adds it to the setup cost
    // where the run pays for the prior (see there).
    const double C = prior_->weights().width, L = 2.0 * prior_->weights().blocks;
    prior_seconds_per_point_ = kPriorSecondsPerMac * (L * C * C + 4.0 * C) + kPriorSecondsPerPoint;
  }
  // A point-symmetric model always computes in float32 (NetworkScorer).
  const bool bf16 = (precision == FilterPrecision::BFloat16 ||
                     (precision == FilterPrecision::Auto && NetworkScorer::bfloat16_supported())) &&
                    !weights_->point_symmetric;
  precision_ = bf16 ? NetworkPrecision::BFloat16 : NetworkPrecision::Float32;
  weights_->check();
  if (weights_->sample_size != (essential ? 5 : 7))
    throw std::invalid_argument("filter: the model's sample size does not match the problem");
  const double w1 = weights_->width1, w2 = weights_->width2, wh = weights_->width_head, m = weights_->sample_size;
  const double passes = weights_->point_symmetric ? 1.0 : 2.0;  // image orders evaluated per sample
  const double macs = passes * (w2 * w1 + m * w2 * w2) + wh * w2 + 3.0 * wh;
  // A constant of the model's size, the same on every kernel level (the adaptive rule then decides alike on every
  // CPU): fitted to the 8-lane float32 kernels (AVX2) of bench/results/ (the shipped distilled and the two reference
  // models within 5-15% of their best times); the fixed part is per pass (pooling, the per-point rows).
  score_seconds_ = 0.055e-6 * passes + 26e-12 * macs;
  cascade_score_seconds_ = cascade_ < 1.0 ? kCascadeSecondsPerSample + cascade_ * score_seconds_ : score_seconds_;
}

const char* input_normalization_name(InputNormalization n) {
  return n == InputNormalization::Camera ? "camera" : "image_unit";
}

bool parse_input_normalization(const char* name, InputNormalization* n) {
  const std::string s(name);
  if (s == "camera") { *n = InputNormalization::Camera; return true; }
  if (s == "image_unit") { *n = InputNormalization::ImageUnit; return true; }
  return false;
}

void filter_input_points(InputNormalization norm, bool essential, const Correspondences& d, const PairInput& in,
                         std::vector<float>* points) {
  if (norm == InputNormalization::Camera && !essential)
    throw std::invalid_argument("filter: a camera-normalized model needs the calibrated (E) problem");
  std::vector<float>& pts = *points;
  pts.resize(size_t(d.n) * 4);
  if (norm == InputNormalization::Camera) {
    for (int i = 0; i < d.n; ++i) {  // conditioned coordinates of E are K^-1 x
      const Vec3 a = d.c1(i), b = d.c2(i);
      pts[4 * i + 0] = float(a(0)); pts[4 * i + 1] = float(a(1));
      pts[4 * i + 2] = float(b(0)); pts[4 * i + 3] = float(b(1));
    }
    return;
  }
  double sx1, sy1, sx2, sy2, ox1, oy1, ox2, oy2;
  unit_scale(d.x1.data(), d.y1.data(), d.n, in.width1, in.height1, &sx1, &sy1, &ox1, &oy1);
  unit_scale(d.x2.data(), d.y2.data(), d.n, in.width2, in.height2, &sx2, &sy2, &ox2, &oy2);
  for (int i = 0; i < d.n; ++i) {
    pts[4 * i + 0] = float(d.x1[i] * sx1 + ox1); pts[4 * i + 1] = float(d.y1[i] * sy1 + oy1);
    pts[4 * i + 2] = float(d.x2[i] * sx2 + ox2); pts[4 * i + 3] = float(d.y2[i] * sy2 + oy2);
  }
}

void normalize_image_points(InputNormalization norm, const double* x, const double* y, int n, const Mat3& K, int W,
                            int H, double* out) {
  if (norm == InputNormalization::Camera) {
    const Mat3 Kinv = K.inverse();
    for (int i = 0; i < n; ++i) {
      const Vec3 p = Correspondences::conditioned(Kinv, x[i], y[i]);
      out[2 * i] = p(0);
      out[2 * i + 1] = p(1);
    }
    return;
  }
  if (n <= 0) return;
  double sx, sy, ox, oy;
  unit_scale(x, y, n, W, H, &sx, &sy, &ox, &oy);
  for (int i = 0; i < n; ++i) {
    out[2 * i] = x[i] * sx + ox;
    out[2 * i + 1] = y[i] * sy + oy;
  }
}

void NetworkRankerFactory::set_input_normalization(InputNormalization n) {
  if (n == InputNormalization::Camera && !essential_)
    throw std::invalid_argument("filter: a camera-normalized model needs the calibrated (E) problem");
  normalization_ = n;
}

std::unique_ptr<SampleRanker> NetworkRankerFactory::make(const Correspondences& d, const PairInput& in) {
  std::vector<float> pts;
  filter_input_points(normalization_, essential_, d, in, &pts);
  if (t_spare && t_spare->same(*weights_, precision_)) {
    std::unique_ptr<NetworkRanker> r = std::move(t_spare);
    r->set_points(pts, d.n);
    r->set_prior(prior_.get(), pts, d.n, cascade_);
    return r;
  }
  auto r = std::make_unique<NetworkRanker>(*weights_, precision_, pts, d.n);
  r->set_prior(prior_.get(), pts, d.n, cascade_);
  return r;
}

void NetworkRankerFactory::release(std::unique_ptr<SampleRanker> r) {
  if (!r) return;
  std::unique_ptr<NetworkRanker> nr(static_cast<NetworkRanker*>(r.release()));  // made by make()
  if (nr->bytes() > kSpareMaxBytes) return;
  nr->clear_prior();
  t_spare = std::move(nr);  // frees the previous spare, if any
}

RankerCosts NetworkRankerFactory::costs(int n) const {
  RankerCosts c;
  c.setup_seconds = 1.6e-7 * n + 2e-5;
  c.weights_seconds = prior_seconds_per_point_ * n;
  c.score_seconds = score_seconds_;
  c.guided_score_seconds = cascade_score_seconds_;
  c.point_weights = prior_ != nullptr;
  return c;
}

}  // namespace nefsac
