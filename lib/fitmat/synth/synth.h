// `fitmat synth`: realistic reference scans with known truth. A turntable sweep of a
// material from synth::library() as a real LiDAR would record it (raster, beam divergence
// by sub-rays, speckle, integer digits, a noisy detection threshold, saturation, range
// noise, holder, clamps and wall), optionally with one or more hidden effects.
#pragma once

#include <fitmat/scan/experiment.h>
#include <fitmat/scan/ply.h>

#include <nlohmann/json.hpp>

#include <cstdint>
#include <filesystem>
#include <map>
#include <string>
#include <vector>

namespace fitmat::synth {

// Effects that synth can hide in a scan; names and parameters are those of the diagnosis
// issues. `--effect NAME=VALUE` sets the first (main) parameter, `NAME.PARAM=VALUE` any.
struct EffectInfo {
    std::string name;
    std::vector<std::string> parameters;  // first is the main one
    std::string meaning;
};
const std::vector<EffectInfo> &effects();

struct Options {
    std::string material = "white_paint";
    std::map<std::string, std::map<std::string, double>> effects;  // effect -> parameter -> value
    std::uint64_t seed = 1;
    int steps = 90;                 // holder angles 0, 1, ... degrees
    double range_m = 1.0;           // sensor to sample centre
    bool horizontal_axis = false;   // turn the holder about +u instead of +v (a second scan)
    // Acquire the even holder angles first, then the odd ones (time_s in that order), so
    // that time and angle no longer move together.
    bool interleaved = false;
    int subrays = 16;               // beam footprint samples
    // The beam's profile across its footprint, of full-angle divergence D (the datasheet's):
    // gaussian, as fitmat's model (sigma = D / 4, the 1/e^2 diameter D); tophat, a uniform
    // disc of diameter D; elliptical, a Gaussian of sigma sqrt(2) D / 4 along the raster's
    // azimuth and D / (4 sqrt(2)) along its elevation (the same area as the round one).
    std::string beam_profile = "gaussian";
    // The range a return reports: mean, the power-weighted mean over its footprint (fitmat's
    // model); strongest, the range of the footprint's strongest part (a receiver that times
    // the pulse's peak).
    std::string range_report = "mean";
    double speckle = 0.05;          // relative 1-sigma of the multiplicative speckle
    double threshold_digits = 1300; // detection threshold every LiDAR has, in the paper's law's digits (digits_law)
    double threshold_noise_digits = 12;   // the same
    bool noise = true;              // false: no speckle, range or threshold noise
    // The receiver (FORMAT.md, sensor.power_from_digits): the paper's exponential law
    // spread over max_digits, a linear law full at the paper law's 2600 digits, or a table
    // that departs from the exponential by up to 15 % between its 17 entries. Thresholds
    // and ceilings given as effects are in its digits; the default threshold is the same
    // power as 1300 digits of the paper's law, its noise the same share of it.
    std::string digits_law = "exponential";
    double max_digits = 4095;
    bool texture = true;            // false: a uniform sample, no spatial texture
};

// Parses "NAME=VALUE" or "NAME.PARAM=VALUE" into `opts.effects`; throws on unknown names.
void add_effect(Options &opts, const std::string &spec);

struct Scan {
    Experiment experiment;
    std::vector<std::vector<PlyVertex>> clouds;  // per step, sensor frame
    nlohmann::json truth;                        // everything the generator knew
};

Scan synthesize(const Options &opts);

// Writes the dataset to `folder` (experiment.json, steps/NNN.ply) and the truth to
// `<folder>.truth.json` beside it, outside the dataset. Both appear atomically.
void write_scan(const Scan &scan, const std::filesystem::path &folder);

// The truth file of a dataset folder.
std::filesystem::path truth_path(const std::filesystem::path &folder);

} // namespace fitmat::synth
