// Structs that host and shaders share, std430 layout (scalars and vec4 only).
// lib/fitmat/engine/kernel.h static_asserts their sizes.
#ifndef FM_TYPES_H
#define FM_TYPES_H

// BSDF family ids (fm/bsdf/*.h); the registry in lib/fitmat/model/bsdf.cpp names them.
const uint FM_DIFFUSE_CLASSIC = 0u;  // Oren-Nayar, libbsdf up to SDK 2024.0
const uint FM_DIFFUSE_FUJII = 1u;    // Fujii's improved Oren-Nayar, SDK 2024.1+
const uint FM_SIMPLE_GLOSSY = 2u;
const uint FM_GGX_SMITH = 3u;
const uint FM_BECKMANN_SMITH = 4u;
const uint FM_NO_LOBE = 0xffffffffu;

// One parameter set of a batch: base BSDF, optional extra lobe, sensor.
struct ParamSet {
    uint family;           // base family id
    float value;           // base tint, 0..1
    float roughness;       // base roughness (family's own meaning)
    uint lobe_family;      // FM_NO_LOBE or a glossy family id
    float lobe_weight;     // tint of the added lobe
    float lobe_roughness;
    float threshold_digits;       // returns below are lost; very negative = none
    float threshold_sigma_digits; // 1 sigma of threshold noise and speckle, digits; 0 = hard threshold
    float ceiling_digits;         // readings clip here
    float speckle_shift_digits;   // lambda * sigma_speckle^2 in digits: tilts survivors near the threshold
    float albedo_scale;           // overall factor on K (1 for a calibrated sensor)
    // A second lobe of lobe_family beside the first (a sharp spike beside a broad sheen);
    // weight 0: none. Counts only beside a first lobe.
    float lobe2_weight;
    float lobe2_roughness;
    float pad0;
    float pad1;
    float pad2;
};

// A parameter set as beams.comp reads it: its BSDF constants (fm/bsdf/terms.h) and its
// receiver's limits, computed once per set on the host rather than in every invocation.
// Flat floats, so that std140 and std430 lay it out alike (64 B).
struct PreparedParams {
    float base_k0;
    float base_k1;
    float base_k2;
    float lobe_k0;
    float lobe_k1;
    float lobe_k2;
    float threshold_power;        // W (fm/sensor.h sensor_limits)
    float ceiling_power;          // W
    float threshold_digits;
    float threshold_sigma_digits;
    float speckle_shift_digits;
    float albedo_scale;
    float lobe2_k0;               // the second lobe's constants (0 without one)
    float lobe2_k1;
    float lobe2_k2;
    float pad;
};

// Per-experiment constants of the sensor law and batch shape.
struct SensorLaw {
    float log_scale;       // ln(scale in W), paper eq. 1
    float log_base;        // ln(base)
    float radiometric_k;   // K in W m^2 sr: P = K f cos(theta) / R^2
    float pad;
};

// One sub-ray's hit on the sample: everything the material needs, independent of its
// parameters. cell = FM_NO_CELL for a miss or a non-sample surface.
struct SubrayHit {
    float geometry;        // K cos(theta) / R^2 / subrays, W sr
    float cos_theta;
    float sin2_theta;      // sin^2(theta), from a cross product (no cancellation near 0)
    uint cell;             // material cell from the texture coordinate
};

// A triangle of the sample mesh in M with texture coordinates (u, v):
// p0_u0 = (p0, u0), e1_du = (p1 - p0, u1 - u0), e2_du = (p2 - p0, u2 - u0),
// v_terms = (v0, v1 - v0, v2 - v0, surface id; 0 = sample, else an occluder).
struct Triangle {
    vec4 p0_u0;
    vec4 e1_du;
    vec4 e2_du;
    vec4 v_terms;
};

#endif
