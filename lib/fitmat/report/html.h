// Small helpers the HTML reports share.
#pragma once

#include <cstdio>
#include <string>

namespace fitmat::report {

// Text for HTML element content and attribute values.
inline std::string html(const std::string &s) {
    std::string o;
    for (char c : s) {
        if (c == '<') o += "&lt;";
        else if (c == '>') o += "&gt;";
        else if (c == '&') o += "&amp;";
        else if (c == '"') o += "&quot;";
        else o += c;
    }
    return o;
}

inline std::string fmt(double v, const char *f = "%.4g") {
    char b[64];
    std::snprintf(b, sizeof b, f, v);
    return b;
}

} // namespace fitmat::report
