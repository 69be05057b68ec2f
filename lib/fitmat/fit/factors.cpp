#include <fitmat/fit/factors.h>
#include <fitmat/core/error.h>
#include <fitmat/grid/metrics.h>

#include <opencv2/photo.hpp>

#include <algorithm>
#include <cmath>
#include <numeric>

namespace fitmat {

namespace {

// Angles between steps wider than this are a hole to inpaint, not a line to draw, deg.
constexpr double kMaxGapDeg = 2.5;
// Weight of the base's own error in the float material reward.
constexpr double kTieBreak = 1e-3;
// Texels each end's linear extrapolation is fitted to.
constexpr int kEndFit = 5;

// The ratio curve of one position resampled at the texel centres; NaN where unmeasured.
std::vector<float> resample(std::vector<std::pair<double, double>> pts, int rows) {
    std::vector<float> out(rows, NAN);
    std::sort(pts.begin(), pts.end());
    for (int j = 0; j < rows && pts.size() >= 1; ++j) {
        double th = (j + 0.5) * 90.0 / rows;
        auto it = std::lower_bound(pts.begin(), pts.end(), std::make_pair(th, -HUGE_VAL));
        if (it == pts.begin() || it == pts.end()) {
            if (it != pts.end() && std::abs(it->first - th) < 1e-9) out[j] = float(it->second);
            continue;
        }
        auto lo = it - 1;
        if (it->first - lo->first > kMaxGapDeg) continue;
        double t = (th - lo->first) / (it->first - lo->first);
        out[j] = float(lo->second + t * (it->second - lo->second));
    }
    return out;
}

// Least-squares line through (index, value) of the given texels, evaluated at x.
float line_at(const std::vector<float> &c, const std::vector<int> &idx, int x) {
    double n = double(idx.size()), sx = 0, sy = 0, sxx = 0, sxy = 0;
    for (int i : idx) { sx += i; sy += c[i]; sxx += double(i) * i; sxy += double(i) * c[i]; }
    double den = n * sxx - sx * sx;
    if (n < 2 || std::abs(den) < 1e-12) return float(sy / std::max(n, 1.0));
    double b = (n * sxy - sx * sy) / den, a = (sy - b * sx) / n;
    return float(a + b * x);
}

void fill_curve(std::vector<float> &c, Ends ends) {
    const int rows = static_cast<int>(c.size());
    std::vector<int> valid;
    for (int j = 0; j < rows; ++j) if (std::isfinite(c[j])) valid.push_back(j);
    if (valid.empty()) { std::fill(c.begin(), c.end(), 1.0f); return; }
    int first = valid.front(), last = valid.back();
    // Interior holes: Navier-Stokes inpainting of the 1 x rows image (OpenCV, as the paper).
    cv::Mat img(rows, 1, CV_32F), mask(rows, 1, CV_8U, cv::Scalar(0));
    bool holes = false;
    for (int j = 0; j < rows; ++j) {
        bool hole = !std::isfinite(c[j]) && j > first && j < last;
        img.at<float>(j) = std::isfinite(c[j]) ? c[j] : 0.0f;
        mask.at<unsigned char>(j) = hole ? 255 : 0;
        holes |= hole;
    }
    if (holes) {
        cv::Mat filled;
        cv::inpaint(img, mask, filled, 3.0, cv::INPAINT_NS);
        for (int j = first; j <= last; ++j) if (!std::isfinite(c[j])) c[j] = filled.at<float>(j);
    }
    if (ends == Ends::hold) {
        std::fill(c.begin(), c.begin() + first, c[first]);
        std::fill(c.begin() + last + 1, c.end(), c[last]);
        return;
    }
    // Ends: linear extrapolation from the nearest measured texels.
    std::vector<int> head(valid.begin(), valid.begin() + std::min<size_t>(kEndFit, valid.size()));
    std::vector<int> tail(valid.end() - std::min<size_t>(kEndFit, valid.size()), valid.end());
    for (int j = 0; j < first; ++j) c[j] = std::max(0.0f, line_at(c, head, j));
    for (int j = last + 1; j < rows; ++j) c[j] = std::max(0.0f, line_at(c, tail, j));
}

} // namespace

Factors compute_factors(const GridSet &ref, const SimGrids &sim, int p, int rows, Ends ends) {
    if (ref.steps() != sim.steps || ref.cells() != sim.cells) throw Error(ErrorKind::bad_input, "factors: grids differ in shape");
    if (rows < 2 || rows > 4096) throw Error(ErrorKind::bad_input, "factors: texture rows must be 2..4096");
    Factors f;
    f.table.cells = ref.cells();
    f.table.rows = rows;
    f.table.values.resize(std::size_t(f.table.cells) * rows);
    f.from_data.resize(f.table.values.size());
    for (int k = 0; k < ref.cells(); ++k) {
        std::vector<std::pair<double, double>> pts;
        for (int s = 0; s < ref.step_limit; ++s) {
            double r = ref.power[ref.at(s, k)], m = sim.power[sim.at(p, s, k)];
            if (std::isfinite(r) && std::isfinite(m) && m > 0) pts.push_back({ref.theta_deg[ref.at(s, k)], r / m});
        }
        std::vector<float> curve = resample(pts, rows);
        for (int j = 0; j < rows; ++j) f.from_data[std::size_t(k) * rows + j] = std::isfinite(curve[j]);
        fill_curve(curve, ends);
        std::copy(curve.begin(), curve.end(), f.table.values.begin() + std::size_t(k) * rows);
    }
    return f;
}

FactorTable encode(const FactorTable &in, Encoding e, EncodingCost *cost) {
    FactorTable out = in;
    std::size_t clipped = 0;
    double worst = 0;
    for (float &v : out.values) {
        float x = std::max(v, 0.0f);
        if (e == Encoding::floating) {
            if (x > kMaxFloatFactor) ++clipped;
            x = std::min(x, kMaxFloatFactor);
        } else {
            if (x > 1.0f) ++clipped;
            float levels = e == Encoding::u8 ? 255.0f : 65535.0f;
            x = std::round(std::min(x, 1.0f) * levels) / levels;
            worst = std::max(worst, double(std::abs(x - std::min(std::max(v, 0.0f), 1.0f))));
        }
        v = x;
    }
    if (cost) {
        cost->clipped_share = out.values.empty() ? 0 : double(clipped) / double(out.values.size());
        cost->max_quantization = worst;
    }
    return out;
}

double material_reward(std::span<const double> ref, std::span<const float> base, int cells, int limit, Encoding e) {
    const float levels = e == Encoding::u8 ? 255.0f : 65535.0f;
    const float cap = e == Encoding::floating ? kMaxFloatFactor : 1.0f;
    thread_local std::vector<float> material;
    material.resize(base.size());
    for (std::size_t i = 0; i < base.size(); ++i) {
        float b = base[i];
        double r = ref[i];
        if (!(b > 0) || !std::isfinite(r) || !std::isfinite(b)) { material[i] = b; continue; }
        float q = std::min(float(r / b), cap);
        if (e != Encoding::floating) q = std::round(q * levels) / levels;
        material[i] = q * b;
    }
    double reward = compare_power(ref, std::span<const float>(material), cells, limit).reward;
    if (e != Encoding::floating) return reward;
    // Float corrects a base exactly wherever it needs less than the cap, so the material's
    // error is only the capped part, often none: add a thousandth of the base's own error,
    // which ranks the bases that need no capping by how little correction they need.
    double base_rmse = 1.0 / compare_power(ref, base, cells, limit).reward;
    return 1.0 / (1.0 / reward + kTieBreak * base_rmse);
}

} // namespace fitmat
