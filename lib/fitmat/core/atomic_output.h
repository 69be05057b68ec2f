// Outputs appear whole or not at all: everything is written into a temporary sibling
// and renamed into place by commit(). A destroyed, uncommitted output removes its
// temporary, so a failure never leaves a half-written result that looks complete.
#pragma once

#include <filesystem>
#include <string>

namespace fitmat {

class AtomicOutput {
public:
    // `target` is the final path (file or folder). The temporary is created beside it.
    explicit AtomicOutput(std::filesystem::path target, bool directory);
    ~AtomicOutput();
    AtomicOutput(const AtomicOutput &) = delete;
    AtomicOutput &operator=(const AtomicOutput &) = delete;

    const std::filesystem::path &path() const { return temp_; }   // where to write now
    const std::filesystem::path &target() const { return target_; }
    // Replaces `target` with what was written. An existing target is replaced whole.
    void commit();

private:
    std::filesystem::path target_, temp_;
    bool committed_ = false;
};

// Writes `text` to `file` through an AtomicOutput: the file appears whole or not at all.
// Throws fitmat::Error (io) naming `file` when it cannot be written.
void write_file_atomically(const std::filesystem::path &file, const std::string &text);

} // namespace fitmat
