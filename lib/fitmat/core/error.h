// Errors the library raises. The library never prints and never exits; it throws
// fitmat::Error, which the C API and the CLI turn into a status or an exit code.
#pragma once

#include <filesystem>
#include <stdexcept>
#include <string>

namespace fitmat {

enum class ErrorKind {
    bad_input,   // a file or value supplied by the user is wrong
    io,          // a file could not be read or written
    limit,       // an input exceeds a documented cap
    device,      // no usable compute device, or a dispatch failed
    internal,    // a bug in fitmat
};

class Error : public std::runtime_error {
public:
    Error(ErrorKind kind, const std::string &message) : std::runtime_error(message), kind_(kind) {}
    ErrorKind kind() const { return kind_; }

private:
    ErrorKind kind_;
};

// "FILE: problem", the one-line form every bad-input message takes.
[[noreturn]] inline void fail(ErrorKind kind, const std::filesystem::path &file, const std::string &problem) {
    throw Error(kind, file.string() + ": " + problem);
}
[[noreturn]] inline void fail_input(const std::filesystem::path &file, const std::string &problem) {
    fail(ErrorKind::bad_input, file, problem);
}

} // namespace fitmat
