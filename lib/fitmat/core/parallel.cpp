#include <fitmat/core/parallel.h>

#include <algorithm>
#include <atomic>
#include <exception>
#include <mutex>
#include <thread>
#include <vector>

namespace fitmat {

void run_jobs(int jobs, int threads, const std::function<void(int)> &fn) {
    std::atomic<int> next{0};
    std::mutex error_lock;
    std::exception_ptr error;
    // A job's exception stops the jobs not yet started and is rethrown here, on the
    // caller's thread: one escaping a helper thread would end the process.
    auto work = [&] {
        for (int j = next++; j < jobs; j = next++) {
            try {
                fn(j);
            } catch (...) {
                std::lock_guard<std::mutex> g(error_lock);
                if (!error) error = std::current_exception();
                next = jobs;
            }
        }
    };
    {
        std::vector<std::jthread> helpers;
        for (int t = 1; t < std::min(threads, jobs); ++t) helpers.emplace_back(work);
        work();
    }  // the helpers join here
    if (error) std::rethrow_exception(error);
}

} // namespace fitmat
