#include "commands.h"

#include <nlohmann/json.hpp>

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
    // `o`: an outcome of fm_batch_fit, {"name", "dataset", "status", "error", "seconds"}.
    void finished(int slot, const nlohmann::json &o) {
        std::lock_guard lock(m_);
        ++done_;
        const std::string status = o["status"], error = o.value("error", "");
        const double seconds = o.value("seconds", 0.0);
        if (status == "fitted") {
            ++fitted_;
            fitted_seconds_ += seconds;
        }
        names_[slot].clear();
        std::string what = status;
        if (status == "fitted") what += " in " + duration(seconds);
        if (status == "skipped") what += " (unchanged since its last fit)";
        if (!error.empty()) what += ": " + error;
        if (tty_) std::fprintf(stderr, "\r\033[K");
        std::fprintf(stderr, "fitmat: [%zu/%zu] %s: %s%s\n", done_, total_, o["name"].get<std::string>().c_str(), what.c_str(),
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
        const fm_fit_options o = fit_options(a->f, !a->no_correct);
        const fm_backend backend = backend_option(a->backend);
        const nlohmann::json items = nlohmann::json::parse(fm::batch_plan(a->datasets));
        const int jobs = std::min<int>(a->jobs, int(items.size()));
        const bool tty = a->progress == "bar" || (a->progress == "auto" && ::isatty(STDERR_FILENO));
        Display display(items.size(), jobs, tty);
        // One context per job, each relaying its fit's stages to its line of the display
        // and stopping it once asked to.
        auto context = [&](int slot, bool say_backend) {
            auto log = [say_backend](int level, const std::string &message) {
                if (level == 2 || (level == 1 && say_backend)) std::cerr << "fitmat: " << (level == 2 ? "warning: " : "") << message << "\n";
            };
            auto progress = [&display, slot](const std::string &stage, double share) {
                display.stage(slot, stage, share);
                return !g_stop;
            };
            return std::make_unique<fm::Context>(backend, -1, log, progress);
        };
        // Check the backend once, up front, and say which one runs; the first job keeps it.
        std::unique_ptr<fm::Context> first = context(0, true);
        std::vector<nlohmann::json> outcomes(items.size());
        for (std::size_t i = 0; i < items.size(); ++i)
            outcomes[i] = {{"name", items[i]["name"]}, {"dataset", items[i]["dataset"]}, {"status", "interrupted"}, {"error", "not started"},
                           {"seconds", 0}};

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
            std::unique_ptr<fm::Context> ctx;
            for (std::size_t i; !g_stop && (i = next++) < items.size();) {
                const std::string name = items[i]["name"], dataset = items[i]["dataset"];
                display.started(slot, name, i);
                try {
                    if (!ctx) ctx = slot == 0 && first ? std::move(first) : context(slot, false);
                    outcomes[i] = nlohmann::json::parse(fm::batch_fit(*ctx, dataset, a->out, name, o, !a->no_diagnose));
                } catch (const fm::Error &e) {
                    outcomes[i]["status"] = "failed";
                    outcomes[i]["error"] = e.what();
                }
                display.finished(slot, outcomes[i]);
            }
        };
        std::vector<std::thread> pool;
        for (int j = 0; j < jobs; ++j) pool.emplace_back(worker, j);
        for (auto &t : pool) t.join();
        display.close();
        fm::batch_index(a->out, nlohmann::json(outcomes).dump());
        sigaction(SIGINT, &old_int, nullptr);
        sigaction(SIGTERM, &old_term, nullptr);

        std::size_t fitted = 0, skipped = 0, failed = 0, unfinished = 0;
        for (const auto &r : outcomes) {
            const std::string status = r["status"];
            ++(status == "fitted" ? fitted : status == "skipped" ? skipped : status == "failed" ? failed : unfinished);
        }
        std::printf("%zu datasets: %zu fitted, %zu unchanged, %zu failed, %zu not finished -> %s/index.html\n", items.size(), fitted, skipped,
                    failed, unfinished, a->out.c_str());
        for (const auto &r : outcomes)
            if (r["status"] == "failed")
                std::fprintf(stderr, "fitmat: error: %s: %s\n", r["name"].get<std::string>().c_str(), r["error"].get<std::string>().c_str());
        if (g_stop) return 128 + (g_signal ? int(g_signal) : SIGINT);
        return failed ? kExitBadInput : kExitOk;
    };
}

} // namespace fitmat::cli
