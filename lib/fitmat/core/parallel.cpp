#include <fitmat/core/parallel.h>

#include <algorithm>
#include <atomic>
#include <thread>
#include <vector>

namespace fitmat {

void run_jobs(int jobs, int threads, const std::function<void(int)> &fn) {
    std::atomic<int> next{0};
    auto work = [&] {
        for (int j = next++; j < jobs; j = next++) fn(j);
    };
    std::vector<std::jthread> helpers;
    for (int t = 1; t < std::min(threads, jobs); ++t) helpers.emplace_back(work);
    work();
}  // the helpers join here

} // namespace fitmat
