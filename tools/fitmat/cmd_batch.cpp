#include "commands.h"

#include <fitmat/batch/batch.h>
#include <fitmat/core/error.h>

#include <omp.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <csignal>
#include <cstdio>
#include <iostream>
#include <memory>
#include <mutex>
#include <thread>

namespace fitmat::cli {

namespace {

// Set from the signal handler; lock-free atomics are async-signal-safe.
std::atomic<bool> g_stop{false};
std::atomic<int> g_signal{0};

extern "C" void on_signal(int sig) {
    if (g_stop.exchange(true)) {   // the second one stops at once
        std::signal(sig, SIG_DFL);
        std::raise(sig);
        return;
    }
    g_signal = sig;
    static const char msg[] = "\nfitmat: stopping: running fits end at their next step and write nothing; "
                              "signal again to stop at once\n";
    [[maybe_unused]] auto n = ::write(STDERR_FILENO, msg, sizeof msg - 1);
}

std::string duration(double s) {
    if (!(s >= 0) || s > 1e6) return "--";
    char b[32];
    int t = int(s + 0.5);
    if (t >= 3600) std::snprintf(b, sizeof b, "%dh%02dm", t / 3600, t / 60 % 60);
    else if (t >= 60) std::snprintf(b, sizeof b, "%dm%02ds", t / 60, t % 60);
    else std::snprintf(b, sizeof b, "%ds", t);
    return b;
}

// Progress on stderr: a redrawn bar with an ETA on a terminal, plain lines otherwise.
class Display {
public:
    Display(std::size_t total, int jobs, bool tty) : total_(total), jobs_(jobs), tty_(tty), stages_(jobs), names_(jobs) {}

    void started(int slot, const std::string &name, std::size_t index) {
        std::lock_guard lock(m_);
        names_[slot] = name;
        stages_[slot] = "starting";
        if (!tty_) std::fprintf(stderr, "fitmat: %s: started (dataset %zu of %zu)\n", name.c_str(), index + 1, total_);
        draw(true);
    }
    void stage(int slot, const std::string &stage, double share) {
        std::lock_guard lock(m_);
        char b[32];
        std::snprintf(b, sizeof b, " %.0f%%", 100 * share);
        stages_[slot] = stage + (share > 0 && share < 1 ? b : "");
        draw(false);
    }
    void finished(int slot, const batch::Outcome &o) {
        std::lock_guard lock(m_);
        ++done_;
        if (o.status == batch::Status::fitted) {
            ++fitted_;
            fitted_seconds_ += o.seconds;
        }
        names_[slot].clear();
        std::string what = batch::status_name(o.status);
        if (o.status == batch::Status::fitted) what += " in " + duration(o.seconds);
        if (o.status == batch::Status::skipped) what += " (unchanged since its last fit)";
        if (!o.error.empty()) what += ": " + o.error;
        if (tty_) std::fprintf(stderr, "\r\033[K");
        std::fprintf(stderr, "fitmat: [%zu/%zu] %s: %s%s\n", done_, total_, o.item.name.c_str(), what.c_str(),
                     tty_ ? "" : ("; ETA " + duration(eta())).c_str());
        draw(true);
    }
    void close() {
        std::lock_guard lock(m_);
        if (tty_) std::fprintf(stderr, "\r\033[K");
        std::fflush(stderr);
    }

private:
    // Remaining datasets at the mean time of those fitted so far, shared by the jobs.
    double eta() const {
        if (fitted_ == 0) return -1;
        double left = double(total_ - done_);
        return fitted_seconds_ / double(fitted_) * left / double(std::min<double>(jobs_, std::max(1.0, left)));
    }
    void draw(bool force) {
        if (!tty_) return;
        auto now = std::chrono::steady_clock::now();
        if (!force && now - last_ < std::chrono::milliseconds(200)) return;
        last_ = now;
        const int width = 28;
        int filled = total_ ? int(double(width) * double(done_) / double(total_)) : width;
        std::string bar(std::size_t(filled), '#');
        bar.resize(width, '.');
        std::string busy;
        for (std::size_t i = 0; i < names_.size(); ++i)
            if (!names_[i].empty()) busy += " | " + names_[i] + ": " + stages_[i];
        std::string line = "[" + bar + "] " + std::to_string(done_) + "/" + std::to_string(total_) + " ETA " + duration(eta()) + busy;
        if (line.size() > 160) line.resize(160);
        std::fprintf(stderr, "\r\033[K%s", line.c_str());
        std::fflush(stderr);
    }

    std::mutex m_;
    std::size_t total_, done_ = 0, fitted_ = 0;
    int jobs_;
    bool tty_;
    double fitted_seconds_ = 0;
    std::vector<std::string> stages_, names_;
    std::chrono::steady_clock::time_point last_{};
};

} // namespace

Runner add_batch(CLI::App &app) {
    auto *cmd = app.add_subcommand("batch", "Fit many datasets into one folder, resumably, with a browsable index");
    struct Args {
        std::vector<std::string> datasets;
        std::string out, backend = "auto", progress = "auto";
        int jobs = 1;
        bool no_diagnose = false, no_correct = false;
        FitArgs f;
    };
    auto a = std::make_shared<Args>();
    cmd->add_option("DATASET", a->datasets, "fitmat-scan/1 folders")->required();
    cmd->add_option("--out", a->out, "output folder: one material folder per dataset, index.html, summary.csv")->required();
    cmd->add_option("--jobs", a->jobs, "datasets fitted at once; the CPU threads are shared among them")->capture_default_str()
        ->check(CLI::Range(1, 64));
    add_fit_options(cmd, a->f);
    cmd->add_flag("--no-diagnose", a->no_diagnose, "skip the diagnosis (its findings column then says 'not run'), and so the corrections");
    cmd->add_flag("--no-correct", a->no_correct, "diagnose, but fit without the sensor and geometry corrections it finds");
    cmd->add_option("--backend", a->backend, "auto, cpu, vulkan")->capture_default_str();
    cmd->add_option("--progress", a->progress, "auto (a bar on a terminal, lines otherwise), bar, lines")->capture_default_str()
        ->check(CLI::IsMember({"auto", "bar", "lines"}));
    cmd->footer("Each dataset is diagnosed, then fitted under the corrections found, as `fitmat fit` does.\n"
                "Each dataset goes to OUT/<folder name>/: the material folder of `fitmat fit` with report.html, a\n"
                "thumbnail, the diagnosis (diagnosis.json, diagnosis/report.html) and batch.json, which records the\n"
                "SHA-256 of the dataset's files, the options and fitmat's version. A dataset whose hash is unchanged\n"
                "since its last fit is skipped, so an interrupted batch resumes where it stopped. A failing dataset is\n"
                "reported and the batch goes on. Ctrl-C or SIGTERM stops the running fits without writing them.\n"
                "Exit status: 0 when every dataset has a material, 1 when any failed, 130/143 when interrupted.");
    return [a]() {
        batch::Options o;
        o.fit = fit_options(a->f);
        o.diagnose = !a->no_diagnose;
        o.correct = !a->no_correct;
        const std::vector<batch::Item> items = batch::plan({a->datasets.begin(), a->datasets.end()});
        const int jobs = std::min<int>(a->jobs, int(items.size()));
        // Check the backend once, up front, and say which one runs; the first job keeps it.
        std::unique_ptr<Engine> first = open_engine(a->backend);
        const bool tty = a->progress == "bar" || (a->progress == "auto" && ::isatty(STDERR_FILENO));
        Display display(items.size(), jobs, tty);
        std::vector<batch::Outcome> outcomes(items.size());
        for (std::size_t i = 0; i < items.size(); ++i) outcomes[i] = {items[i], batch::Status::interrupted, "not started", 0};

        struct sigaction sa {};
        sa.sa_handler = on_signal;
        sigemptyset(&sa.sa_mask);
        struct sigaction old_int {}, old_term {};
        sigaction(SIGINT, &sa, &old_int);
        sigaction(SIGTERM, &sa, &old_term);

        std::atomic<std::size_t> next{0};
        const int threads = std::max(1, omp_get_num_procs() / jobs);
        auto worker = [&](int slot) {
            omp_set_num_threads(threads);   // this thread's OpenMP teams
            std::unique_ptr<Engine> engine;
            for (std::size_t i; !g_stop && (i = next++) < items.size();) {
                display.started(slot, items[i].name, i);
                if (!engine) {
                    try {
                        engine = slot == 0 && first ? std::move(first) : make_engine(parse_backend(a->backend));
                    } catch (const Error &e) {
                        outcomes[i] = {items[i], batch::Status::failed, e.what(), 0};
                        display.finished(slot, outcomes[i]);
                        continue;
                    }
                }
                outcomes[i] = batch::fit_one(items[i], a->out, o, *engine,
                                             [&](const std::string &s, double x) { display.stage(slot, s, x); }, &g_stop);
                display.finished(slot, outcomes[i]);
            }
        };
        std::vector<std::thread> pool;
        for (int j = 0; j < jobs; ++j) pool.emplace_back(worker, j);
        for (auto &t : pool) t.join();
        display.close();
        batch::write_index(a->out, outcomes);
        sigaction(SIGINT, &old_int, nullptr);
        sigaction(SIGTERM, &old_term, nullptr);

        std::size_t n[4] = {0, 0, 0, 0};
        for (const auto &r : outcomes) ++n[int(r.status)];
        std::printf("%zu datasets: %zu fitted, %zu unchanged, %zu failed, %zu not finished -> %s/index.html\n", items.size(), n[0], n[1],
                    n[2], n[3], a->out.c_str());
        for (const auto &r : outcomes)
            if (r.status == batch::Status::failed) std::fprintf(stderr, "fitmat: error: %s: %s\n", r.item.name.c_str(), r.error.c_str());
        if (g_stop) return 128 + (g_signal ? int(g_signal) : SIGINT);
        return n[2] ? kExitBadInput : kExitOk;
    };
}

} // namespace fitmat::cli
