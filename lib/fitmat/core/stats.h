// Robust statistics shared by the diagnosis and the knife edge.
#pragma once

#include <algorithm>
#include <cstddef>
#include <limits>
#include <vector>

namespace fitmat {

// 1 sigma of a normal from its median absolute deviation: 1 / Phi^-1(3/4).
inline constexpr double kMadToSigma = 1.4826;

// The upper median (the element at size / 2 in sorted order), `empty` where there is none.
template <class T> T median(std::vector<T> v, T empty = std::numeric_limits<T>::quiet_NaN()) {
    if (v.empty()) return empty;
    auto mid = v.begin() + std::ptrdiff_t(v.size() / 2);
    std::nth_element(v.begin(), mid, v.end());
    return *mid;
}

} // namespace fitmat
