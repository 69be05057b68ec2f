#include <fitmat/core/atomic_output.h>
#include <fitmat/core/error.h>

#include <fstream>
#include <random>
#include <system_error>

namespace fs = std::filesystem;

namespace fitmat {

namespace {
fs::path temp_sibling(const fs::path &target) {
    std::random_device rd;
    auto name = "." + target.filename().string() + ".tmp-" + std::to_string(rd() % 1000000000u);
    return target.parent_path() / name;
}
} // namespace

AtomicOutput::AtomicOutput(fs::path target, bool directory) : target_(std::move(target)) {
    if (target_.filename().empty()) target_ = target_.parent_path();
    std::error_code ec;
    auto parent = target_.parent_path();
    if (!parent.empty()) fs::create_directories(parent, ec);
    if (ec) fail(ErrorKind::io, parent, "cannot create folder: " + ec.message());
    temp_ = temp_sibling(target_);
    if (directory) {
        fs::create_directory(temp_, ec);
        if (ec) fail(ErrorKind::io, temp_, "cannot create folder: " + ec.message());
    }
}

AtomicOutput::~AtomicOutput() {
    if (committed_) return;
    std::error_code ec;
    fs::remove_all(temp_, ec); // best effort: nothing to report from a destructor
}

void AtomicOutput::commit() {
    std::error_code ec;
    if (fs::is_directory(target_) && fs::is_directory(temp_)) {
        // rename() cannot replace a non-empty folder: move the old one aside first.
        auto old = temp_sibling(target_);
        fs::rename(target_, old, ec);
        if (ec) fail(ErrorKind::io, target_, "cannot replace: " + ec.message());
        fs::rename(temp_, target_, ec);
        if (ec) {
            fs::rename(old, target_);
            fail(ErrorKind::io, target_, "cannot replace: " + ec.message());
        }
        fs::remove_all(old, ec);
    } else {
        fs::rename(temp_, target_, ec);
        if (ec) fail(ErrorKind::io, target_, "cannot write: " + ec.message());
    }
    committed_ = true;
}

void write_file_atomically(const fs::path &file, const std::string &text) {
    AtomicOutput out(file, false);
    {
        std::ofstream f(out.path(), std::ios::binary);
        f << text;
        f.close();
        if (!f) fail(ErrorKind::io, file, "write failed");
    }
    out.commit();
}

} // namespace fitmat
