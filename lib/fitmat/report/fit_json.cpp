#include <fitmat/report/fit_json.h>
#include <fitmat/model/bsdf.h>
#include <fitmat/report/diagnosis_json.h>

namespace fitmat::report {

namespace {

using nlohmann::json;

json metrics_json(const GridMetrics &m) {
    return {{"mae_w", m.mean_mae}, {"mre", m.mean_mre}, {"rmse_w", m.mean_rmse}, {"reward", m.reward}, {"step_limit", m.step_limit}};
}

json base_json(const Material &m) {
    json j = {{"family", bsdf_family(m.family).name}, {"mdl", bsdf_family(m.family).mdl}, {"value", m.value}, {"roughness", m.roughness}};
    if (m.has_lobe())
        j["lobe"] = {{"family", bsdf_family(m.lobe_family).name}, {"mdl", bsdf_family(m.lobe_family).mdl}, {"weight", m.lobe_weight},
                     {"roughness", m.lobe_roughness}};
    if (m.has_second_lobe()) j["lobe2"] = {{"weight", m.lobe2_weight}, {"roughness", m.lobe2_roughness}};
    j["kind"] = m.cell_scale.empty() ? "single" : "physical";
    return j;
}

json shape_json(const PhysicalBase &b) {
    json j = {{"family", bsdf_family(b.family).name}, {"roughness", b.roughness}};
    if (b.lobe_family != kernel::FM_NO_LOBE)
        j["lobe"] = {{"family", bsdf_family(b.lobe_family).name}, {"weight", b.lobe_weight}, {"roughness", b.lobe_roughness}};
    if (b.lobe_family != kernel::FM_NO_LOBE && b.lobe2_weight > 0) j["lobe2"] = {{"weight", b.lobe2_weight}, {"roughness", b.lobe2_roughness}};
    return j;
}

json fitted_json(const diagnose::PhysicalFitReport &p) {
    json j = {{"without_lobe", shape_json(p.without_lobe)},
            {"with_lobe", shape_json(p.with_lobe)},
            {"chi2_power", {{"without_lobe", p.chi2_without_lobe}, {"with_lobe", p.chi2_with_lobe}}},
            {"heldout_chi2_power", {{"without_lobe", p.heldout_chi2_without_lobe}, {"with_lobe", p.heldout_chi2_with_lobe}}},
            {"lobe_heldout_gain", p.lobe_heldout_gain},
            {"min_lobe_gain", p.min_lobe_gain},
            {"lobe_kept", p.lobe_kept},
            {"folds", p.folds},
            {"rule", "each family alone, a diffuse body with a GGX lobe, a GGX sheen with a sharper GGX lobe, and a diffuse body with two GGX "
                     "lobes (the second seeded at least twice as sharp or as broad as the first), fitted by batched grids to the power residuals "
                     "with the per-cell albedo profiled; the lobe is kept when its k-fold held-out power chi^2 (albedo "
                     "profiled on the other steps) is at least min_lobe_gain below the best family alone, the second lobe when "
                     "it is min_lobe_gain below the better of those two"}};
    if (p.two_lobes_tried) {
        j["with_two_lobes"] = shape_json(p.with_two_lobes);
        j["chi2_power"]["with_two_lobes"] = p.chi2_with_two_lobes;
        j["heldout_chi2_power"]["with_two_lobes"] = p.heldout_chi2_with_two_lobes;
        j["two_lobes_heldout_gain"] = p.two_lobes_heldout_gain;
        j["two_lobes_kept"] = p.two_lobes_kept;
    }
    return j;
}

json score_json(const BaseScore &s) {
    json j = {{"in_sample", metrics_json(s.in_sample)}, {"base_only", metrics_json(s.base_only)}, {"clipped_share", s.clipped_share},
              {"base", base_json(s.base)}};
    if (s.held_out) j["held_out"] = {{"folds", s.held_out->folds}, {"mre", s.held_out->mre}, {"rmse_w", s.held_out->rmse_w}};
    return j;
}

json bases_json(const BaseComparison &b) {
    json j = json::object();
    if (b.physical) {
        j["physical"] = score_json(*b.physical);
        j["physical"]["fitted"] = b.physical_fitted ? fitted_json(*b.physical_fitted) : json(nullptr);
    }
    if (b.single) j["single"] = score_json(*b.single);
    if (b.heldout_gain_of_physical) j["heldout_gain_of_physical"] = *b.heldout_gain_of_physical;
    j["chosen"] = b.physical_chosen ? "physical" : "single";
    j["why"] = b.why;
    return j;
}

json encodings_json(const std::vector<EncodingScore> &encodings) {
    json j = json::object();
    for (const EncodingScore &e : encodings) {
        json &en = j[encoding_name(e.encoding)];
        en = {{"clipped_share", e.clipped_share}, {"max_quantization", e.max_quantization}, {"in_sample", metrics_json(e.in_sample)}};
        if (e.own_fit)
            en["own_fit"] = {{"base", base_json(e.own_fit->base)}, {"in_sample", metrics_json(e.own_fit->in_sample)},
                             {"gain_over_u8", e.own_fit->gain_over_u8}};
    }
    return j;
}

json held_out_json(const std::optional<HeldOutBySmoothing> &h) {
    if (!h) return nullptr;
    json by = json::array();
    for (const SmoothingScore &w : h->by_smoothing) by.push_back({{"smoothing_deg", w.smoothing_deg}, {"mre", w.mre}, {"rmse_w", w.rmse_w}});
    const SmoothingScore &none = h->by_smoothing.front();
    return {{"folds", h->folds},
            {"by_smoothing", by},
            {"best_smoothing_deg", h->best_smoothing_deg},
            {"unsmoothed_rmse_w", none.rmse_w},
            {"unsmoothed_mre", none.mre},
            {"best_rmse_w", h->best_rmse_w},
            {"smoothing_gain", 1.0 - h->best_rmse_w / none.rmse_w}};
}

} // namespace

json fit_json(const FitResult &r) {
    const FitSummary &s = r.summary;
    const Material &m = r.material;
    json base = base_json(m);
    base["chosen_by"] = s.chosen_by;
    json optimizers = json::array(), finalists = json::array();
    for (const OptimizerRecord &o : s.optimizers)
        optimizers.push_back({{"algorithm", o.algorithm}, {"family", bsdf_family(o.family).name}, {"value", o.value},
                              {"roughness", o.roughness}, {"reward", o.reward}, {"evaluations", o.evaluations}, {"seconds", o.seconds}});
    for (const FinalistRecord &f : s.finalists)
        finalists.push_back({{"family", bsdf_family(f.family).name}, {"value", f.value}, {"roughness", f.roughness}, {"from", f.from},
                             {"material_reward", f.material_reward}});
    return {{"schema", "fitmat-fit/1"},
            {"material", m.name},
            {"grid", m.grid},
            {"encoding", encoding_name(m.encoding)},
            {"base", base},
            {"bases", bases_json(s.bases)},
            {"step_limit", r.reference.step_limit},
            {"optimizers", optimizers},
            {"finalists", finalists},
            {"metrics",
             {{"base_only", metrics_json(s.base_only)},
              {"in_sample", metrics_json(s.in_sample)},
              {"in_sample_uncorrected", metrics_json(s.in_sample_uncorrected)}}},
            {"reproduction",
             {{"reproduces", s.reproduction.reproduces},
              {"mre", s.reproduction.mre},
              {"threshold_mre", kReproduceMre},
              {"why", s.reproduction.why},
              {"clipped_share", s.reproduction.clipped_share}}},
            {"warnings", s.warnings},
            {"reflectance", s.reflectance_absolute ? "absolute" : "relative"},
            {"radiometric_constant", radiometric_json(s.radiometric)},
            {"encodings", encodings_json(s.encodings)},
            {"measured_texels", s.measured_texels},
            {"smoothing_deg", s.smoothing_deg},
            {"corrections", s.corrections.json()},
            {"held_out", held_out_json(s.held_out)}};
}

} // namespace fitmat::report
