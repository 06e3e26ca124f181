// The thread pool (nefsac/parallel.hpp) that every multi-threaded path uses: each task runs exactly once on any
// thread count; an exception in a task is rethrown on the caller after the join (never std::terminate); when
// threads cannot be created (an address-space limit, in a forked child) the work finishes on fewer threads.
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <stdexcept>
#include <vector>

#include "check.hpp"
#include "nefsac/estimators/prepare.hpp"
#include "nefsac/parallel.hpp"

using namespace nefsac;

#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__)
#define NT_SANITIZED 1
#elif defined(__has_feature)
#if __has_feature(address_sanitizer) || __has_feature(thread_sanitizer)
#define NT_SANITIZED 1
#endif
#endif

TEST_CASE("parallel_for runs every task once on any thread count") {
  for (int threads : {0, 1, 2, 7, 64}) {
    for (size_t count : {size_t(0), size_t(1), size_t(5), size_t(1000)}) {
      std::vector<std::atomic<int>> hits(count);
      for (auto& h : hits) h = 0;
      const int used = parallel_for(count, threads, [&](size_t i) { ++hits[i]; });
      CHECK(used >= 1);
      for (size_t i = 0; i < count; ++i) CHECK_MSG(hits[i] == 1, "threads %d count %zu task %zu", threads, count, i);
    }
  }
}

TEST_CASE("an exception in a task is rethrown after the join") {
  for (int threads : {1, 2, 8}) {
    std::atomic<int> ran{0};
    bool caught = false;
    try {
      parallel_for(10000, threads, [&](size_t i) {
        ++ran;
        if (i == 37) throw std::runtime_error("task 37");
      });
    } catch (const std::runtime_error& e) {
      caught = std::string(e.what()) == "task 37";
    }
    CHECK_MSG(caught, "threads %d", threads);
    CHECK(ran >= 38 && ran <= 10000);  // the others stop taking tasks
  }
  // run_batch (the estimators' batches) too
  bool caught = false;
  try {
    run_batch(64, 4, [](size_t i) -> Result {
      if (i == 63) throw std::bad_alloc();
      return Result{};
    });
  } catch (const std::bad_alloc&) {
    caught = true;
  }
  CHECK(caught);
}

#ifndef NT_SANITIZED
TEST_CASE("thread creation failure: fewer threads, all tasks done (child under RLIMIT_AS)") {
  // Under user-mode emulation (the aarch64 cross build's ctest, NEFSAC_EMULATED), the limit would bind the
  // emulator's own reservation of the guest's address space, not the threads' stacks.
  if (std::getenv("NEFSAC_EMULATED")) {
    std::printf("skipped under emulation\n");
    return;
  }
  std::fflush(stdout);
  const pid_t pid = fork();
  if (pid == 0) {
    // Room for the work, not for 255 thread stacks of 8 MB each.
    long pages = 0;
    std::ifstream("/proc/self/statm") >> pages;
    const rlim_t lim = rlim_t(pages) * rlim_t(sysconf(_SC_PAGESIZE)) + (rlim_t(64) << 20);
    rlimit rl{lim, lim};
    if (setrlimit(RLIMIT_AS, &rl) != 0) _exit(3);
    std::vector<std::atomic<int>> hits(4096);
    for (auto& h : hits) h = 0;
    int used = 0;
    try {
      used = parallel_for(hits.size(), 256, [&](size_t i) { ++hits[i]; });
    } catch (...) {
      _exit(4);
    }
    for (auto& h : hits)
      if (h != 1) _exit(5);
    _exit(used < 256 ? 0 : 6);  // some thread creations failed, and the run went on
  }
  int status = 0;
  CHECK(pid > 0 && waitpid(pid, &status, 0) == pid);
  CHECK_MSG(WIFEXITED(status) && WEXITSTATUS(status) == 0, "child status %d (signal %d)",
            WIFEXITED(status) ? WEXITSTATUS(status) : -1, WIFSIGNALED(status) ? WTERMSIG(status) : 0);
}
#endif

TEST_MAIN()
