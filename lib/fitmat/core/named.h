// Looking up an entry of a registry by its `name`, with the one error every lookup gives.
#pragma once

#include <fitmat/core/error.h>

#include <string>

namespace fitmat {

// The entry of `entries` whose .name is `name`; otherwise throws a bad-input Error
// "unknown WHAT 'name' (known: a, b, c)".
template <class Range> const auto &find_named(const Range &entries, const std::string &name, const std::string &what) {
    std::string known;
    for (const auto &e : entries) {
        if (e.name == name) return e;
        known += (known.empty() ? "" : ", ") + e.name;
    }
    throw Error(ErrorKind::bad_input, "unknown " + what + " '" + name + "' (known: " + known + ")");
}

} // namespace fitmat
