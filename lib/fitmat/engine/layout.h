// What the forward model needs of an experiment that does not depend on the material:
// the mesh, poses, raster, sub-ray pattern, the beams that matter, and the fixed sparse
// matrix of grid weights (eqs. 2-3) per step. Built once; every parameter batch reuses it.
#pragma once

#include <fitmat/engine/kernel.h>
#include <fitmat/grid/grid_spec.h>
#include <fitmat/scan/experiment.h>

#include <glm/mat4x4.hpp>

#include <cstdint>
#include <vector>

namespace fitmat {

// The sample geometry in M: triangles with texture coordinates. The default is
// the plate's rectangle around the ROI, its texture coordinates mapping the ROI onto
// [0, 1]^2 so that cell (i, j) of the material is grid position (i, j).
struct Mesh {
    std::vector<kernel::Triangle> triangles;

    // Adds a quad p0, p0+du, p0+du+dv, p0+dv facing +du x +dv, with the given texture
    // coordinates at p0 and increments along du and dv, and a surface id (0 = sample).
    void add_quad(glm::dvec3 p0, glm::dvec3 du, glm::dvec3 dv, glm::dvec2 uv0, glm::dvec2 duv_u, glm::dvec2 duv_v, int surface = 0);
    // The plate: the ROI grown by `margin` (m) on each side, at n = 0.
    static Mesh plate(const Roi &roi, double margin);
};

struct SimOptions {
    int subrays = 8;                 // footprint samples per beam
    std::uint64_t seed = 1;          // of the fixed sub-ray pattern
    double divergence_mrad = -1;     // < 0: the sensor's datasheet value
    double plate_margin_m = 0.04;    // default mesh: ROI grown by this
    bool all_beams = false;          // false: only beams that reach a grid window
    glm::dmat4 sample_correction{1}; // applied in M before every pose (holder tilt etc.)
    double angle_offset_deg = 0;     // added to every step's angle about the turntable axis
    // Returns a reader grids sit where range noise put them, along the beam: at grazing
    // incidence that moves them by sigma_r sin(theta) across the surface, into windows the
    // ideal central ray misses. With range_samples > 1 each beam enters the grid weights
    // at that many positions along it (fixed normal quantiles of the datasheet's range
    // noise), so the simulated grids are the expected grids of a noisy reader.
    int range_samples = 1;
    // Material cells per grid cell along each axis: the factor table's cells are a grid
    // of (n * material_subdivision)^2 over the same ROI, so that a material can vary
    // within a grid cell (the diagnosis's albedo is a bilinear field, problem.cpp).
    int material_subdivision = 1;
    // Per step, per raster beam (elevation-major; a step's vector may be empty): beams left
    // out of the grids, as compute_grids' left_out leaves their returns out of the reader's
    // (the diagnosis's mixed returns, diagnose/problem.h). They are no active beam.
    std::vector<std::vector<char>> left_out_beams;
};

struct Layout {
    GridSpec spec;
    int steps = 0, subrays = 0;
    kernel::SensorLaw law{};
    Mesh mesh;
    std::vector<glm::mat4> sensor_to_sample;   // per step, S -> M
    std::vector<glm::vec4> raster;             // unit beam directions in S
    std::vector<glm::vec4> pattern;            // sub-ray offsets (x, y) rad, zw unused
    std::vector<std::uint32_t> beam_raster;    // per active beam: its raster index
    std::vector<std::uint32_t> step_begin;     // steps + 1 offsets into the active beams
    std::vector<glm::vec2> beam_hit_uv;        // central ray's hit on the surface plane, m
    // CSR over rows step * cells + cell: the active beams whose central ray hits the
    // window, each with its eq. 3 weight (1/d^4, or 1 for the coincident ones alone).
    // With range samples, a beam enters a row once, with the sum of its samples' weights
    // and their number (row_samples); a row's entry count (row_entries, for the missing
    // fraction) is the number of its (beam, sample) pairs.
    std::vector<std::uint32_t> row_begin, row_beam;
    std::vector<float> row_weight, row_samples, row_entries;
    std::uint64_t id = 0;                      // unique per layout, for backend caches

    int range_samples = 1;                     // range samples per beam (see SimOptions and row_samples)
    int material_n = 0;                        // material cells per axis (SimOptions::material_subdivision)

    int beams() const { return static_cast<int>(beam_raster.size()); }
    int cells() const { return spec.cells(); }
    int material_cells() const { return material_n * material_n; }
    int step_of(int beam) const;
};

Layout make_layout(const Experiment &experiment, const GridSpec &spec, const SimOptions &options = {});

// The turntable axis and centre of a sweep, estimated from the nominal poses:
// the rotation axis of pose_k * pose_0^-1 averaged over steps, through the sample
// centre. Returns M -> S pose of step k turned by extra_deg about that axis.
glm::dmat4 turned_pose(const Experiment &experiment, int step, double extra_deg);
// The turntable axis turned_pose turns about, a unit vector in S: from the steps' relative
// rotations, weighted by their angle, or the sample's +v axis where the steps do not turn.
glm::dvec3 turntable_axis(const Experiment &experiment);

// Sub-ray offsets (rad, two transverse angles) of a Gaussian beam whose 1/e^2 full angle is
// `divergence_mrad` (sigma = divergence / 4 on each axis), as n rays: a sunflower (Vogel)
// spiral whose radii are the midpoint quantiles of the beam's radial (Rayleigh) law, turned
// by an angle drawn from `seed`, then standardised: centred, decorrelated, and each axis
// scaled to sigma. One ray is the central ray. The engine's footprint and synth's.
std::vector<glm::dvec2> beam_footprint(int n, double divergence_mrad, std::uint64_t seed);
// The two axes perpendicular to a beam's unit direction that beam_footprint's offsets are
// taken along (a = dir x up, b = dir x a, up = +z unless the beam is within 26 deg of it):
// the double twin of shaders/fm/trace.h's subray_direction, for synth and the knife edge.
struct BeamAxes { glm::dvec3 a, b; };
BeamAxes beam_axes(const glm::dvec3 &dir);

} // namespace fitmat
