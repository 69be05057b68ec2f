// What the libFuzzer harnesses share: the input as a file (the readers under test take
// paths), and splitting one input into parts at a separator line.
#pragma once

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <string>
#include <string_view>
#include <unistd.h>
#include <vector>

namespace fitmat::fuzz {

// A folder of its own for this process, emptied per input and removed when it exits.
inline std::filesystem::path scratch() {
    struct Dir {
        std::filesystem::path path = std::filesystem::temp_directory_path() / ("fitmat-fuzz-" + std::to_string(::getpid()));
        ~Dir() {
            std::error_code ec;
            std::filesystem::remove_all(path, ec);
        }
    };
    static const Dir dir;
    std::error_code ec;
    std::filesystem::remove_all(dir.path, ec);
    std::filesystem::create_directories(dir.path);
    return dir.path;
}

inline void write(const std::filesystem::path &file, std::string_view bytes) {
    std::filesystem::create_directories(file.parent_path());
    std::ofstream f(file, std::ios::binary);
    f.write(bytes.data(), std::streamsize(bytes.size()));
}

// Parts separated by lines holding only "---".
inline std::vector<std::string_view> split(const std::uint8_t *data, std::size_t size) {
    std::string_view s(reinterpret_cast<const char *>(data), size);
    std::vector<std::string_view> parts;
    for (;;) {
        std::size_t at = s.find("\n---\n");
        if (at == std::string_view::npos) break;
        parts.push_back(s.substr(0, at));
        s.remove_prefix(at + 5);
    }
    parts.push_back(s);
    return parts;
}

} // namespace fitmat::fuzz
