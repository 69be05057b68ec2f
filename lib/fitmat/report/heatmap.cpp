#include <fitmat/report/plot.h>
#include <fitmat/core/error.h>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>

namespace fs = std::filesystem;

namespace fitmat::report {

namespace {

const cv::Scalar kInk(40, 40, 40), kGrid(225, 225, 225), kWhite(255, 255, 255), kHole(200, 200, 200);
constexpr int kFont = cv::FONT_HERSHEY_SIMPLEX;

cv::Scalar bgr(unsigned rgb) { return cv::Scalar(rgb & 0xff, (rgb >> 8) & 0xff, (rgb >> 16) & 0xff); }

std::string num(double v) {
    char b[32];
    double a = std::abs(v);
    if (a != 0 && (a < 1e-2 || a >= 1e4)) std::snprintf(b, sizeof b, "%.2e", v);
    else std::snprintf(b, sizeof b, "%.3g", v);
    return b;
}

void text(cv::Mat &img, const std::string &s, cv::Point at, double scale = 0.45, int align = 0) {
    int base = 0;
    cv::Size sz = cv::getTextSize(s, kFont, scale, 1, &base);
    if (align == 1) at.x -= sz.width / 2;
    if (align == 2) at.x -= sz.width;
    cv::putText(img, s, at, kFont, scale, kInk, 1, cv::LINE_AA);
}

// "Nice" tick positions covering [lo, hi].
std::vector<double> ticks(double lo, double hi, int want = 6) {
    double span = hi - lo;
    if (!(span > 0)) return {lo};
    double raw = span / want, mag = std::pow(10.0, std::floor(std::log10(raw)));
    double step = mag * (raw / mag < 1.5 ? 1 : raw / mag < 3 ? 2 : raw / mag < 7 ? 5 : 10);
    std::vector<double> t;
    for (double v = std::ceil(lo / step) * step; v <= hi + 1e-9 * span; v += step) t.push_back(std::abs(v) < 1e-12 * step ? 0 : v);
    return t;
}

void save(const fs::path &file, const cv::Mat &img) {
    std::vector<unsigned char> buf;
    if (!cv::imencode(".png", img, buf)) fail(ErrorKind::io, file, "cannot encode PNG");
    FILE *f = std::fopen(file.c_str(), "wb");
    if (!f) fail(ErrorKind::io, file, "cannot open for writing");
    bool ok = std::fwrite(buf.data(), 1, buf.size(), f) == buf.size();
    ok = std::fclose(f) == 0 && ok;
    if (!ok) fail(ErrorKind::io, file, "write failed");
}

cv::Vec3b viridis(double t) {
    static cv::Mat lut;
    if (lut.empty()) {
        cv::Mat ramp(1, 256, CV_8UC1);
        for (int i = 0; i < 256; ++i) ramp.at<unsigned char>(i) = static_cast<unsigned char>(i);
        cv::applyColorMap(ramp, lut, cv::COLORMAP_VIRIDIS);
    }
    int i = std::clamp(static_cast<int>(std::lround(t * 255)), 0, 255);
    return lut.at<cv::Vec3b>(i);
}

} // namespace

void write_png(const fs::path &file, const LinePlot &p) {
    cv::Mat img(p.height, p.width, CV_8UC3, kWhite);
    const int L = 112, R = 30, T = 40, B = 60;
    cv::Rect box(L, T, p.width - L - R, p.height - T - B);
    double x0 = INFINITY, x1 = -INFINITY, y0 = INFINITY, y1 = -INFINITY;
    for (const auto &s : p.series)
        for (size_t i = 0; i < s.x.size(); ++i)
            if (std::isfinite(s.x[i]) && std::isfinite(s.y[i])) {
                x0 = std::min(x0, s.x[i]); x1 = std::max(x1, s.x[i]);
                y0 = std::min(y0, s.y[i]); y1 = std::max(y1, s.y[i]);
            }
    if (!std::isfinite(x0)) { x0 = 0; x1 = 1; y0 = 0; y1 = 1; }
    if (x1 == x0) x1 = x0 + 1;
    if (y1 == y0) { y1 = y0 + 1; }
    y0 = std::min(y0, 0.0);
    double pad = 0.05 * (y1 - y0);
    y1 += pad;
    auto X = [&](double x) { return box.x + int(std::lround((x - x0) / (x1 - x0) * box.width)); };
    auto Y = [&](double y) { return box.y + box.height - int(std::lround((y - y0) / (y1 - y0) * box.height)); };
    for (double t : ticks(x0, x1)) {
        cv::line(img, {X(t), box.y}, {X(t), box.y + box.height}, kGrid);
        text(img, num(t), {X(t), box.y + box.height + 18}, 0.42, 1);
    }
    for (double t : ticks(y0, y1)) {
        cv::line(img, {box.x, Y(t)}, {box.x + box.width, Y(t)}, kGrid);
        text(img, num(t), {box.x - 6, Y(t) + 5}, 0.42, 2);
    }
    cv::rectangle(img, box, kInk);
    for (double m : p.vertical_markers)
        if (m >= x0 && m <= x1) cv::line(img, {X(m), box.y}, {X(m), box.y + box.height}, cv::Scalar(60, 60, 220), 2);
    for (const auto &s : p.series) {
        cv::Mat layer = img.clone();
        for (size_t i = 1; i < s.x.size(); ++i)
            if (std::isfinite(s.y[i - 1]) && std::isfinite(s.y[i]) && std::isfinite(s.x[i - 1]) && std::isfinite(s.x[i]))
                cv::line(layer, {X(s.x[i - 1]), Y(s.y[i - 1])}, {X(s.x[i]), Y(s.y[i])}, bgr(s.rgb), s.thickness, cv::LINE_AA);
        cv::addWeighted(layer, s.alpha, img, 1 - s.alpha, 0, img);
    }
    for (size_t i = 0, row = 0; i < p.legend.size() && i < p.series.size(); ++i) {
        if (p.legend[i].empty()) continue;
        int y = box.y + 18 + 20 * int(row++);
        cv::line(img, {box.x + box.width - 190, y - 5}, {box.x + box.width - 160, y - 5}, bgr(p.series[i].rgb), 2);
        text(img, p.legend[i], {box.x + box.width - 152, y});
    }
    text(img, p.title, {p.width / 2, 26}, 0.6, 1);
    text(img, p.x_label, {box.x + box.width / 2, p.height - 18}, 0.5, 1);
    cv::Mat ylab(30, box.height, CV_8UC3, kWhite);
    text(ylab, p.y_label, {box.height / 2, 20}, 0.5, 1);
    cv::rotate(ylab, ylab, cv::ROTATE_90_COUNTERCLOCKWISE);
    ylab.copyTo(img(cv::Rect(2, box.y, 30, box.height)));
    if (p.scaled_width > 0 && p.scaled_width < p.width)
        cv::resize(img, img, {p.scaled_width, int(std::lround(double(p.height) * p.scaled_width / p.width))}, 0, 0, cv::INTER_AREA);
    save(file, img);
}

void write_png(const fs::path &file, const ContactSheet &s) {
    if (s.n <= 0 || s.panels.empty()) fail(ErrorKind::bad_input, file, "nothing to draw");
    const int cols = std::min<int>(10, static_cast<int>(s.panels.size()));
    const int rows = (static_cast<int>(s.panels.size()) + cols - 1) / cols;
    const int px = std::max(2, (s.panels.size() == 1 ? 384 : 96) / s.n), tile = px * s.n, gap = 22;
    const int W = std::max(cols * (tile + 8) + 140, 720), H = rows * (tile + gap) + 60;
    cv::Mat img(H, W, CV_8UC3, kWhite);
    auto tf = [&](double v) { return s.log_scale ? std::log10(v) : v; };
    double lo = INFINITY, hi = -INFINITY;
    for (const auto &p : s.panels)
        for (double v : p)
            if (std::isfinite(v) && (!s.log_scale || v > 0)) { lo = std::min(lo, tf(v)); hi = std::max(hi, tf(v)); }
    if (!std::isfinite(lo)) { lo = 0; hi = 1; }
    if (hi == lo) hi = lo + 1;
    for (size_t k = 0; k < s.panels.size(); ++k) {
        int ox = 10 + int(k % cols) * (tile + 8), oy = 40 + int(k / cols) * (tile + gap);
        for (int i = 0; i < s.n; ++i)
            for (int j = 0; j < s.n; ++j) {
                double v = s.panels[k][i * s.n + j];
                bool hole = !std::isfinite(v) || (s.log_scale && v <= 0);
                cv::Scalar c = hole ? kHole : cv::Scalar(viridis((tf(v) - lo) / (hi - lo)));
                int y = oy + (s.n - 1 - i) * px; // row 0 (lowest v) at the bottom
                cv::rectangle(img, cv::Rect(ox + j * px, y, px, px), c, cv::FILLED);
                if (hole && px >= 4) cv::line(img, {ox + j * px, y + px - 1}, {ox + j * px + px - 1, y}, kWhite);
            }
        if (k < s.labels.size()) text(img, s.labels[k], {ox + tile / 2, oy + tile + 15}, 0.38, 1);
    }
    // Colour scale.
    int bx = W - 110, by = 40, bh = std::max(120, H - 100);
    for (int y = 0; y < bh; ++y)
        cv::line(img, {bx, by + y}, {bx + 18, by + y}, cv::Scalar(viridis(1.0 - double(y) / (bh - 1))));
    cv::rectangle(img, cv::Rect(bx, by, 18, bh), kInk);
    for (double t : ticks(lo, hi, 5)) {
        int y = by + int(std::lround((1 - (t - lo) / (hi - lo)) * (bh - 1)));
        cv::line(img, {bx + 18, y}, {bx + 23, y}, kInk);
        text(img, s.log_scale ? num(std::pow(10.0, t)) : num(t), {bx + 26, y + 4}, 0.36);
    }
    text(img, s.unit, {bx, by - 10}, 0.4);
    cv::rectangle(img, cv::Rect(bx, by + bh + 10, 14, 14), kHole, cv::FILLED);
    text(img, "no value", {bx + 18, by + bh + 22}, 0.36);
    text(img, s.title, {10, 24}, 0.6);
    save(file, img);
}

} // namespace fitmat::report
