#include "commands.h"

#include <fitmat/synth/materials.h>
#include <fitmat/synth/synth.h>

#include <iostream>
#include <memory>

namespace fitmat::cli {

Runner add_synth(CLI::App &app) {
    auto *cmd = app.add_subcommand("synth", "Write a realistic synthetic reference scan (fitmat-scan/1) with known truth");
    auto o = std::make_shared<synth::Options>();
    auto out = std::make_shared<std::string>();
    auto fx = std::make_shared<std::vector<std::string>>();
    auto list = std::make_shared<bool>(false);
    std::string materials, effects;
    for (const auto &m : synth::library()) materials += "\n    " + m.name + ": " + m.description;
    materials += "\nMeasured shapes (real retro-reflection curves, times the albedo texture; measured:NAME where NAME is unique):";
    for (const auto &m : synth::measured_library()) materials += "\n    " + m.name;
    for (const auto &e : synth::effects()) {
        effects += "\n    " + e.name + " (";
        for (size_t i = 0; i < e.parameters.size(); ++i) effects += (i ? ", " : "") + e.parameters[i];
        effects += "): " + e.meaning;
    }
    cmd->footer("Materials:" + materials + "\nEffects (VALUE sets the first parameter; NAME.PARAM=VALUE sets any):" + effects +
                "\nThe truth goes to OUT.truth.json, beside the dataset and outside it.");
    cmd->add_option("OUT", *out, "dataset folder to write (replaced whole if it exists)");
    cmd->add_option("--material", o->material, "material of the library or a measured shape (see below)")->capture_default_str();
    // One value an occurrence: CLI11 would otherwise let a vector option take the words after
    // it too, and `--effect X OUT` would lose OUT.
    cmd->add_option("--effect", *fx, "hide an effect: NAME=VALUE or NAME.PARAM=VALUE (repeatable)")->allow_extra_args(false);
    cmd->add_option("--seed", o->seed, "random seed")->capture_default_str();
    cmd->add_option("--steps", o->steps, "holder angles 0..STEPS-1 degrees")->capture_default_str()->check(CLI::Range(1, 90));
    cmd->add_option("--range", o->range_m, "sensor to sample distance, m")->capture_default_str();
    cmd->add_flag("--horizontal-axis", o->horizontal_axis, "turn the holder about +u instead of +v (a second scan)");
    cmd->add_flag("--interleaved", o->interleaved, "acquire the even holder angles first, then the odd ones (time_s in that order)");
    cmd->add_option("--digits-law", o->digits_law,
                    "the receiver's law: exponential (the paper's, spread over --max-digits), linear (full scale at 57 mW) or "
                    "table (17 entries, up to 15 % off the exponential)")
        ->capture_default_str();
    cmd->add_option("--max-digits", o->max_digits, "the receiver's full-scale reading (255: 8 bits, 4095: 12, 65535: 16)")->capture_default_str();
    cmd->add_option("--subrays", o->subrays, "sub-rays per beam footprint")->capture_default_str();
    cmd->add_option("--beam-profile", o->beam_profile,
                    "gaussian (fitmat's model: sigma a quarter of the divergence), tophat (a uniform disc as wide as the divergence) "
                    "or elliptical (a Gaussian sqrt 2 wider along azimuth, sqrt 2 narrower along elevation)")
        ->capture_default_str()
        ->check(CLI::IsMember({"gaussian", "tophat", "elliptical"}));
    cmd->add_option("--range-report", o->range_report,
                    "the range a return reports: mean (power-weighted over its footprint, fitmat's model) or strongest (its strongest part's)")
        ->capture_default_str()
        ->check(CLI::IsMember({"mean", "strongest"}));
    cmd->add_option("--threshold", o->threshold_digits, "detection threshold of the sensor, in digits of the paper's law (eq. 1) whatever --digits-law")->capture_default_str();
    cmd->add_flag("--no-noise", [o](std::int64_t) { o->noise = false; }, "no speckle, range or threshold noise");
    cmd->add_flag("--no-texture", [o](std::int64_t) { o->texture = false; }, "a uniform sample without spatial texture");
    cmd->add_flag("--list", *list, "list materials and effects, then exit");
    return [cmd, o, out, fx, list]() {
        if (*list) {
            std::cout << cmd->get_footer() << "\n";
            return kExitOk;
        }
        if (out->empty()) throw CLI::RequiredError("OUT");
        for (const auto &s : *fx) synth::add_effect(*o, s);
        synth::find_material(o->material);
        synth::Scan scan = synth::synthesize(*o);
        synth::write_scan(scan, *out);
        std::size_t points = 0;
        for (const auto &c : scan.clouds) points += c.size();
        std::cout << "wrote " << *out << ": " << o->material << ", " << scan.clouds.size() << " steps, " << points
                  << " returns; truth in " << synth::truth_path(*out).string() << "\n";
        return kExitOk;
    };
}

} // namespace fitmat::cli
