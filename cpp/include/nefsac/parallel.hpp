// The one thread pool of the native code: every multi-threaded path (the estimators' batches, the labelling,
// the bindings' split of a scoring batch) runs its work through parallel_for.
//
// - Exceptions are transported: a task that throws stops the others from taking new tasks, and the first
//   exception is rethrown on the calling thread after every worker has joined (never std::terminate).
// - Thread creation may fail (std::system_error when the process is out of threads or address space for their
//   stacks, std::bad_alloc): the workers that started are kept and the run goes on with fewer threads, down to
//   the calling thread alone, which always takes part.
// - Tasks are handed out dynamically (an atomic counter), so a task must not depend on which thread runs it.
#pragma once
#include <algorithm>
#include <atomic>
#include <cstddef>
#include <exception>
#include <mutex>
#include <thread>
#include <vector>

namespace nefsac {

// Threads to use for `tasks` tasks: threads <= 0 means all cores; never more than the tasks, at least 1.
inline int resolve_thread_count(int threads, size_t tasks) {
  if (threads <= 0) threads = int(std::max(1u, std::thread::hardware_concurrency()));
  return int(std::max<size_t>(1, std::min<size_t>(size_t(threads), tasks)));
}

// Runs fn(i) for every i in [0, count) on up to `threads` threads (<= 0: all cores), the calling thread
// included. Returns the number of threads that ran (1 when no extra thread could be started). Rethrows the
// first exception a task threw once all threads have joined; the remaining tasks are then not run.
template <class Fn>
int parallel_for(size_t count, int threads, Fn&& fn) {
  if (count == 0) return 1;
  threads = resolve_thread_count(threads, count);
  if (threads == 1) {
    for (size_t i = 0; i < count; ++i) fn(i);
    return 1;
  }
  std::atomic<size_t> next{0};
  std::atomic<bool> failed{false};
  std::mutex error_mu;
  std::exception_ptr error;
  auto worker = [&]() noexcept {
    try {
      while (!failed.load(std::memory_order_relaxed)) {
        const size_t i = next.fetch_add(1);
        if (i >= count) break;
        fn(i);
      }
    } catch (...) {
      std::lock_guard<std::mutex> lock(error_mu);
      if (!error) error = std::current_exception();
      failed.store(true);
    }
  };
  std::vector<std::thread> pool;
  try {
    pool.reserve(size_t(threads - 1));
    for (int t = 1; t < threads; ++t) pool.emplace_back(worker);
  } catch (...) {
    // Out of threads or memory for their stacks: go on with those that started (and this thread).
  }
  worker();
  for (auto& th : pool) th.join();
  if (error) std::rethrow_exception(error);
  return int(pool.size()) + 1;
}

}  // namespace nefsac
