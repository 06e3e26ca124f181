// Minimal, dependency-free test harness for the C++ unit tests (one executable per file, run by ctest).
#pragma once
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <functional>
#include <string>
#include <vector>

namespace nefsac_test {
struct Case { const char* name; std::function<void()> fn; };
inline std::vector<Case>& registry() { static std::vector<Case> r; return r; }
inline int& failures() { static int f = 0; return f; }
struct Registrar { Registrar(const char* n, std::function<void()> f) { registry().push_back({n, std::move(f)}); } };
inline int run_all() {
  int failed_cases = 0;
  for (auto& c : registry()) {
    int before = failures();
    c.fn();
    bool ok = failures() == before;
    std::printf("[%s] %s\n", ok ? " OK " : "FAIL", c.name);
    if (!ok) ++failed_cases;
  }
  std::printf("%d passed, %d failed\n", int(registry().size()) - failed_cases, failed_cases);
  return failed_cases == 0 ? 0 : 1;
}
}  // namespace nefsac_test

#define NT_CAT2(a, b) a##b
#define NT_CAT(a, b) NT_CAT2(a, b)
#define TEST_CASE(name) \
  static void NT_CAT(test_fn_, __LINE__)(); \
  static nefsac_test::Registrar NT_CAT(test_reg_, __LINE__)(name, NT_CAT(test_fn_, __LINE__)); \
  static void NT_CAT(test_fn_, __LINE__)()
#define CHECK(cond) do { if (!(cond)) { std::printf("  %s:%d: CHECK(%s) failed\n", __FILE__, __LINE__, #cond); ++nefsac_test::failures(); } } while (0)
#define CHECK_MSG(cond, ...) do { if (!(cond)) { std::printf("  %s:%d: CHECK(%s) failed: ", __FILE__, __LINE__, #cond); std::printf(__VA_ARGS__); std::printf("\n"); ++nefsac_test::failures(); } } while (0)
#define CHECK_NEAR(a, b, tol) do { double _a = (a), _b = (b); if (!(std::abs(_a - _b) <= (tol))) { std::printf("  %s:%d: CHECK_NEAR(%s, %s) failed: %.12g vs %.12g (tol %.3g)\n", __FILE__, __LINE__, #a, #b, _a, _b, double(tol)); ++nefsac_test::failures(); } } while (0)
#define TEST_MAIN() int main() { return nefsac_test::run_all(); }
