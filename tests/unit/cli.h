// Runs the fitmat CLI as a user would, capturing its exit code and output.
#pragma once

#include "helpers.h"

#include <cstdlib>
#include <fstream>
#include <sstream>
#include <string>
#include <sys/wait.h>

namespace fitmat::test {

struct CliResult {
    int code = -1;
    std::string out, err;
};

inline std::string slurp(const std::filesystem::path &p) {
    std::ifstream f(p);
    std::stringstream ss;
    ss << f.rdbuf();
    return ss.str();
}

// `env` is a prefix of VAR=value assignments for the command.
inline CliResult run_cli_env(const std::string &env, const std::string &args) {
    TempDir io;
    std::string cmd = env + "'" + FITMAT_CLI + "' " + args + " >'" + (io / "out").string() + "' 2>'" + (io / "err").string() + "'";
    int status = std::system(cmd.c_str());
    CliResult r;
    r.code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
    r.out = slurp(io / "out");
    r.err = slurp(io / "err");
    return r;
}

inline CliResult run_cli(const std::string &args) { return run_cli_env("", args); }

inline int lines(const std::string &s) {
    int n = 0;
    for (char c : s) n += c == '\n';
    return n;
}

} // namespace fitmat::test
