// A parallel loop whose threads end with it: for work that runs between dispatches of a
// CPU Vulkan driver (lavapipe), whose own threads need the cores next.
#pragma once

#include <functional>

namespace fitmat {

// Runs fn(0) .. fn(jobs - 1) on up to `threads` threads, the caller's among them, each
// taking the next job from a shared counter, and returns when all have run. The first
// exception a job throws is rethrown once every thread has stopped; jobs not yet started
// then do not run. An OpenMP loop does the same, but its threads then spin-wait for the next loop
// (libgomp's default wait policy) and take the cores from the driver's next dispatch
// (lavapipe runs on the same cores).
void run_jobs(int jobs, int threads, const std::function<void(int)> &fn);

} // namespace fitmat
