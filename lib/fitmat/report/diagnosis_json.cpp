#include <fitmat/report/diagnosis_json.h>
#include <fitmat/model/bsdf.h>

#include <cmath>
#include <string>

namespace fitmat::report {

using nlohmann::json;
using namespace fitmat::diagnose;

namespace {

json named_json(const NamedValues &v) {
    json j = json::object();
    for (const NamedValue &x : v) j[x.name] = x.value;
    return j;
}

json model_json(const Model &m) {
    json j = {{"family", bsdf_family(m.family).name}, {"roughness", m.roughness}};
    for (const auto &e : effects()) {
        if (!e.active(m)) continue;
        json p;
        auto v = e.get(m);
        for (std::size_t i = 0; i < v.size(); ++i) p[e.parameters[i].name] = v[i];
        j["effects"][e.name] = p;
    }
    return j;
}

json free_shape_json(const FreeShape &f) {
    json j;
    if (f.search) {
        const ShapeSearch &s = *f.search;
        j = {{"search", true}, {s.parameter, s.value}, {"uncertainty", s.uncertainty}, {"fold_values", s.fold_values},
             {"heldout_rmse_before", s.rms_before}, {"heldout_rmse_after", s.rms_after}, {"gain", s.gain},
             {"gain_likelihood", s.gain_likelihood}, {"z", s.z}, {"range_chi2_before", s.range_chi2_before},
             {"range_chi2_after", s.range_chi2_after}, {"points", s.points}, {"seconds", s.seconds}};
    } else if (f.test) {
        const FreeShapeTest &t = *f.test;
        j = {{"heldout_rmse_before", t.heldout_rmse_before}, {"heldout_rmse_after", t.heldout_rmse_after}, {"gain", t.gain},
             {"z", t.z}, {"min_gain", t.min_gain}, {"seconds", t.seconds}};
    }
    j["passes"] = f.passes;
    return j;
}

json finding_json(const Finding &f) {
    json j = {{"effect", f.effect},
              {"parameters", named_json(f.parameters)},
              {"uncertainty", named_json(f.uncertainty)},
              {"heldout_rmse_before", f.heldout_rmse_before},
              {"heldout_rmse_after", f.heldout_rmse_after},
              {"gain", f.gain},
              {"meaning", f.meaning}};
    if (f.delta_bic) j["delta_bic"] = *f.delta_bic;
    if (!f.bsdf.empty()) j["bsdf"] = f.bsdf;
    if (!f.readings.empty()) {
        j["readings"] = named_json(f.readings);
        j["digits"] = "parameters are in the digits of the exponential law the engine models this sensor with (through its "
                      "readings at the low end and at max_digits); 'readings' gives them in the sensor's own";
    }
    if (f.free_shape) j["free_shape"] = free_shape_json(*f.free_shape);
    if (!f.same_rotation_as.empty()) {
        j["same_rotation_as"] = f.same_rotation_as;
        j["note"] = "the turntable turns about the sample's own +u axis on this sweep, so a turntable offset and a holder "
                    "tilt are the same rotation and no data of this scan can tell them apart; a second scan about the other "
                    "axis can";
    }
    if (f.edge) {
        json ev = knife_edge_json(*f.edge);
        ev["grid_heldout_rmse_before"] = f.grid_heldout_rmse_before;
        ev["grid_heldout_rmse_after"] = f.grid_heldout_rmse_after;
        j["evidence"] = ev;
    }
    if (f.plateau)
        j["evidence"] = {{"method", "plateau: a clipping sensor reads its ceiling for every return above it, so returns pile onto "
                                    "one reading below max_digits"},
                         {"returns_on_top_reading", f.plateau->first}, {"mean_returns_per_reading_below", f.plateau->second}};
    if (f.subcell) {
        const Subcell &s = *f.subcell;
        j["resolving_grid"] = s.resolving_grid;
        j["evidence"] = {{"log10_p", s.log10_p}, {"steps_seen", s.steps_seen}, {"outlier_returns", s.outliers}, {"returns", s.returns},
                         {"return_sigma", s.sigma}, {"raster_spacing_m", s.raster_spacing_m},
                         {"rmse_units", "robust sigmas of ln(measured / expected) of the held-out returns near the feature"}};
    }
    if (!f.resolution.empty()) j["resolution"] = f.resolution;
    return j;
}

json candidate_json(const CandidateRecord &c) {
    json params = named_json(c.parameters);
    params["base_roughness"] = c.base_roughness;
    json j = {{"stage", c.stage}, {"effect", c.effect}, {"parameters", params}, {"gain", c.gain}, {"delta_bic", c.delta_bic},
              {"z", c.z}, {"seconds", c.seconds}, {"rmse", c.rmse}, {"rmse_before", c.rmse_before},
              {"in_sample_gain", c.in_sample_gain}, {"heldout_rmse_after", c.heldout_rmse_after}, {"fold_rmse", c.fold_rmse},
              {"kept", c.kept}};
    if (c.free_shape) j["free_shape"] = free_shape_json(*c.free_shape);
    if (!c.why_not.empty()) j["why_not"] = c.why_not;
    return j;
}

json revision_json(const Revision &r) {
    json j = {{"stage", r.stage},
              {"from", {{"family", bsdf_family(r.from.family).name}, {"roughness", r.from.roughness}}},
              {"to", {{"family", bsdf_family(r.to.family).name}, {"roughness", r.to.roughness}}},
              {"heldout_rmse_before", r.heldout_rmse_before},
              {"heldout_rmse_after", r.heldout_rmse_after},
              {"gain", r.gain},
              {"delta_bic", r.delta_bic},
              {"why", r.why}};
    if (r.z) j["z"] = *r.z;
    if (r.whole_model) j["model"] = model_json(r.to);
    return j;
}

json stage_scores(const Stage &s) {
    return {{"rmse", s.in_sample.rms()},
            {"heldout_rmse", s.heldout_rms},
            {"power_rmse_relative", s.in_sample.rel_rmse()},
            {"heldout_power_rmse_relative", s.heldout_rel_rmse}};
}

} // namespace

json knife_edge_json(const diagnose::KnifeEdge &k) {
    json j = {{"method", "knife edge: the returns across the plate's edges (ISO 11146-3's moving knife edge)"},
                        {"measured", k.measured},
                        {"datasheet_mrad", k.datasheet_mrad}};
    if (!k.measured) {
        j["reason"] = k.reason;
        return j;
    }
    json edges_j = json::array();
    for (const auto &e : k.edges)
        edges_j.push_back({{"axis", e.axis}, {"side", e.side}, {"position_m", e.position_m}, {"contrast", e.contrast}, {"steps", e.steps},
                           {"returns", e.returns}, {"lost", e.lost}, {"clipped", e.clipped}, {"explained", e.explained}});
    j.update({{"divergence_mrad", k.divergence_mrad},
              {"interval_mrad", {k.lo_mrad, k.hi_mrad}},
              {"interval", "95%, block bootstrap over steps"},
              {"wider_than_datasheet", k.wider()},
              {"rule", "wider when the interval's low end exceeds " + std::to_string(diagnose::kWiderThanDatasheet).substr(0, 4) +
                           " times the datasheet's divergence and the measured beam predicts held-out steps' edge returns better"},
              {"heldout_rmse_datasheet", k.heldout_rmse_datasheet},
              {"heldout_rmse_measured", k.heldout_rmse_measured},
              {"gain", k.gain},
              {"rmse_units", "RMS relative residual, (power - fit) / power, of the edge windows' returns in held-out steps (k-fold); a "
                             "clipped reading counts -2 ln P sigma^2 in place of its squared residual (a Tobit likelihood)"},
              {"offset_nuisance_deg", k.offset_deg},
              {"tilt_nuisance_deg", k.tilt_deg},
              {"returns", k.returns},
              {"censored",
               {{"ceiling_digits", std::isfinite(k.ceiling_digits) ? json(k.ceiling_digits) : json()},
                {"about", "readings clipped at the ceiling enter as censored readings (a Tobit likelihood), not as values (null: "
                          "none clipped); beams lost under the detection threshold enter as no value at all, but a side of a "
                          "step's window whose beams were all lost is counted, and its level tied (tied_levels)"}}},
              {"tied_levels",
               {{"used", k.tie.used},
                {"ratio_at_mean_angle", k.tie.ratio},
                {"ln_ratio_per_45deg", k.tie.ln_slope},
                {"about", "where one side of a step's window read nothing (all lost or clipped), its level was the other's times "
                          "this ratio, exp(ln_ratio_per_45deg (angle - mean angle) / 45 deg), fitted with the divergence"}}},
              {"edges", edges_j},
              {"profile",
               {{"offset_sigmas", k.profile_z},
                {"plate_share", k.profile_share},
                {"about", "mean share of the plate, (power - beyond) / (plate - beyond) at each step's fitted levels, of the "
                          "returns across the kept edges, by their offset beyond the edge in sigmas of the datasheet's "
                          "footprint there; a beam of divergence D crosses as Phi(-offset * datasheet / D)"}}}});
    return j;
}

json covariate_json(const diagnose::CovariateTest &t) {
    json b = json::array();
    for (const auto &x : t.bins)
        b.push_back({{"lo", x.lo}, {"hi", x.hi}, {"n", x.n}, {"mean_residual", x.mean_z}, {"mean_relative_residual", x.mean_relative}});
    json j = {{"covariate", t.covariate},  {"unit", t.unit},       {"statistic", t.statistic},         {"p_value", t.p_value},
                        {"p_adjusted", t.p_adjusted}, {"share", t.share},   {"design_effect", t.design_effect}, {"spearman", t.spearman},
                        {"bins", b},               {"unexplained", t.unexplained}};
    if (!t.moves_with.empty()) j["moves_with"] = t.moves_with;
    if (!t.reported_with.empty()) j["reported_with"] = t.reported_with;
    if (std::isfinite(t.p_conditional)) j["p_conditional"] = t.p_conditional;
    if (!t.explained_by.empty()) j["explained_by"] = t.explained_by;
    if (!t.description.empty()) j["description"] = t.description;
    return j;
}

json radiometric_json(const diagnose::RelativeScale &c) {
    json tried = json::array();
    for (const diagnose::RelativeScale::Try &t : c.tried)
        tried.push_back({{"scale", t.scale}, {"heldout_chi2_power", t.heldout_chi2}, {"at_bound", t.at_bound}, {"corrected", t.corrected}});
    json j = {{"value", c.constant}, {"units", "W m^2 sr"}, {"calibrated", c.calibrated}, {"relative_scale", c.scale}, {"tried", tried},
              {"min_gain", diagnose::kMinScaleGain}, {"seconds", c.seconds}};
    if (!c.why.empty()) j["why"] = c.why;
    return j;
}

json diagnosis_json(const Diagnosis &d) {
    const Stage &first = d.stages.front(), &last = d.stages.back();
    const Options &o = d.options;
    json tried = json::array(), kept = json::array(), findings = json::array(), revisions = json::array(), unexplained = json::array(),
         tests = json::array(), candidates = json::array(), timing = json::array();
    for (const FamilyTried &f : d.families_tried)
        tried.push_back({{"family", bsdf_family(f.family).name}, {"roughness", f.roughness}, {"rms", f.rms}});
    for (std::uint32_t f : d.families_kept) kept.push_back(bsdf_family(f).name);
    for (const Finding &f : d.findings) findings.push_back(finding_json(f));
    for (const Revision &r : d.revisions) revisions.push_back(revision_json(r));
    for (const CovariateTest &t : d.covariate_tests) {
        tests.push_back(covariate_json(t));
        if (!t.unexplained) continue;
        unexplained.push_back({{"covariate", t.covariate}, {"statistic", t.statistic}, {"p_value", t.p_adjusted},
                               {"p_value_unadjusted", t.p_value}, {"share", t.share}, {"moves_with", t.moves_with},
                               {"description", t.description}});
        if (std::isfinite(t.p_conditional)) unexplained.back()["p_value_conditional"] = t.p_conditional;
    }
    for (const CandidateRecord &c : d.candidates) candidates.push_back(candidate_json(c));
    for (const StageTime &t : d.timing) timing.push_back({{"stage", t.stage}, {"seconds", t.seconds}});
    json baseline = stage_scores(first);
    baseline.update({{"family", bsdf_family(first.model.family).name},
                     {"roughness", first.model.roughness},
                     {"fold_rmse", first.fold_rms},
                     {"families_tried", tried},
                     {"families_kept", kept}});
    json time = {{"stages", timing}, {"simulations", d.simulations}, {"backend", d.backend}, {"seconds", d.seconds}};
    if (d.seconds_with_grids) time["seconds_with_grids"] = *d.seconds_with_grids;
    return {{"schema", "fitmat-diagnosis/1"},
            {"material", d.material},
            {"grid", d.grid},
            {"baseline", baseline},
            {"findings", findings},
            {"base_revisions", revisions},
            {"beam_width", d.beam_width ? knife_edge_json(*d.beam_width) : json(nullptr)},
            {"unexplained", unexplained},
            {"covariate_tests",
             {{"tests", tests},
              {"alpha", o.unexplained.alpha},
              {"min_share", o.unexplained.min_share},
              {"permutations", o.unexplained.permutations},
              {"rule", "binned means of the final model's noise-normalised power residuals in quantile bins of each covariate, "
                       "over a design effect from neighbouring residuals' correlation; permutation p-value, Holm-adjusted "
                       "over the covariates; flagged when the adjusted p < alpha and the bins explain at least min_share "
                       "of the residual variance. Flagged covariates that move together (|rank correlation| > 0.9) are one "
                       "group, reported once on the member with the largest share (moves_with); the groups are kept in "
                       "order of share, each where its bins still pass on the residuals less the kept groups' bin means "
                       "(p_conditional, Holm multipliers in that order)"}}},
            {"radiometric_constant", radiometric_json(d.radiometric)},
            {"model", model_json(last.model)},
            {"final", stage_scores(last)},
            {"candidates", candidates},
            {"noise", {{"return_spread", d.return_spread}, {"step_scale", d.step_scale}, {"range_sigma_m", d.range_sigma_m}}},
            {"selection",
             {{"folds", o.folds},
              {"min_gain", o.min_gain},
              {"min_z", o.min_z},
              {"min_bic_drop", o.min_bic_drop},
              {"max_gain_ratio", o.max_gain_ratio},
              {"rule", "kept when the paired test of held-out squared residuals against the model before it gives z > min_z, the "
                       "held-out gain is at least min_gain, the quasi-BIC falls by more than min_bic_drop and the held-out gain "
                       "is at most max_gain_ratio times the in-sample gain; the largest gain of those kept is selected"}}},
            {"rmse_units", "noise-normalised RMS of the power, missing-fraction and range residuals (1 = at the data's noise)"},
            {"timing", time}};
}

} // namespace fitmat::report
