// Random network weights shared by the C++ tests: the NeFSAC sample network (NetworkWeights) and the
// correspondence prior (PriorWeights), seeded.
#pragma once
#include <cmath>
#include <random>
#include <vector>

#include "nefsac/filter/network.hpp"
#include "nefsac/filter/prior.hpp"

namespace nefsac_test {
using nefsac::NetworkWeights;
using nefsac::PriorWeights;

inline NetworkWeights random_weights(int m, int w1, int w2, int wh, unsigned seed) {
  std::mt19937 rng(seed);
  NetworkWeights w;
  w.sample_size = m;
  w.width1 = w1, w.width2 = w2, w.width_head = wh;
  auto fill = [&](std::vector<float>& v, std::size_t n, int fan_in) {
    std::normal_distribution<float> nd(0.f, 1.f / std::sqrt(float(fan_in)));
    v.resize(n);
    for (auto& x : v) x = nd(rng);
  };
  fill(w.mlp1_w0, std::size_t(w1) * 4, 4);
  fill(w.mlp1_b0, w1, 4);
  fill(w.mlp1_w1, std::size_t(w1) * w1, w1);
  fill(w.mlp1_b1, w1, w1);
  fill(w.mlp2_w0, std::size_t(w2) * 2 * w1, 2 * w1);
  fill(w.mlp2_b0, w2, 2 * w1);
  fill(w.mlp2_w1, std::size_t(w2) * w2, w2);
  fill(w.mlp2_b1, w2, w2);
  fill(w.fin_w0, std::size_t(wh) * w2, w2);
  fill(w.fin_b0, wh, w2);
  fill(w.fin_w1, std::size_t(3) * wh, wh);
  fill(w.fin_b1, 3, wh);
  w.aggr[0] = 0.7f, w.aggr[1] = 0.85f, w.aggr[2] = -0.01f;
  return w;
}

inline PriorWeights random_prior(int C, int blocks, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<float> nd(0.f, 1.f);
  auto fill = [&](std::vector<float>& v, std::size_t n, float s) {
    v.resize(n);
    for (auto& x : v) x = s * nd(rng);
  };
  PriorWeights w;
  w.width = C;
  w.blocks = blocks;
  fill(w.in_w, std::size_t(C) * 4, 0.5f);
  fill(w.in_b, C, 0.5f);
  fill(w.layer_w, std::size_t(2 * blocks) * C * C, 1.f / std::sqrt(float(C)));
  fill(w.scale, std::size_t(2 * blocks) * C, 1.f);
  fill(w.shift, std::size_t(2 * blocks) * C, 0.5f);
  fill(w.out_w, C, 0.5f);
  w.out_b = 0.25f;
  return w;
}

}  // namespace nefsac_test
