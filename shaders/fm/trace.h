// Ray casting against the sample mesh in M (Moller-Trumbore), and the sub-ray
// directions of a beam. Shared by shaders/trace.comp and the CPU backend.
#ifndef FM_TRACE_H
#define FM_TRACE_H

struct MeshHit {
    float t;        // distance along the unit direction, m; negative = no hit
    float u;        // texture coordinate
    float v;
    float cos_theta; // between -dir and the triangle's front normal
    float sin2_theta;
    uint surface;
};

FM_INLINE MeshHit no_hit() {
    MeshHit h;
    h.t = -1.0f;
    h.u = 0.0f;
    h.v = 0.0f;
    h.cos_theta = 0.0f;
    h.sin2_theta = 1.0f;
    h.surface = 0u;
    return h;
}

// Tests one triangle; keeps the nearer of it and `best`. Hits only the front face
// (normal e1 x e2 towards the ray origin): the sample is seen from its front.
FM_INLINE MeshHit hit_triangle(Triangle tri, vec3 o, vec3 d, MeshHit best) {
    vec3 e1 = vec3(tri.e1_du.x, tri.e1_du.y, tri.e1_du.z);
    vec3 e2 = vec3(tri.e2_du.x, tri.e2_du.y, tri.e2_du.z);
    vec3 p0 = vec3(tri.p0_u0.x, tri.p0_u0.y, tri.p0_u0.z);
    vec3 pv = cross(d, e2);
    float det = dot(e1, pv);
    if (det < 1e-12f) return best;             // parallel, or seen from behind (det = -d.(e1 x e2))
    float inv = 1.0f / det;
    vec3 tv = o - p0;
    float b1 = dot(tv, pv) * inv;
    // A small tolerance keeps rays through a shared edge from slipping between triangles.
    const float eps = 1e-6f;
    if (b1 < -eps || b1 > 1.0f + eps) return best;
    vec3 qv = cross(tv, e1);
    float b2 = dot(d, qv) * inv;
    if (b2 < -eps || b1 + b2 > 1.0f + eps) return best;
    float t = dot(e2, qv) * inv;
    if (t <= 0.0f || (best.t >= 0.0f && t >= best.t)) return best;
    vec3 n = normalize(cross(e1, e2));
    MeshHit h;
    h.t = t;
    h.u = tri.p0_u0.w + b1 * tri.e1_du.w + b2 * tri.e2_du.w;
    h.v = tri.v_terms.x + b1 * tri.v_terms.y + b2 * tri.v_terms.z;
    h.cos_theta = clamp(-dot(n, d), 0.0f, 1.0f);
    vec3 nd = cross(n, d);
    h.sin2_theta = min(dot(nd, nd), 1.0f);
    h.surface = uint(tri.v_terms.w);
    return h;
}

// Direction of a sub-ray: the beam's unit direction offset by a small angle (ox, oy) rad
// along two axes perpendicular to it.
FM_INLINE vec3 subray_direction(vec3 beam, float ox, float oy) {
    vec3 up = abs(beam.z) < 0.9f ? vec3(0.0f, 0.0f, 1.0f) : vec3(1.0f, 0.0f, 0.0f);
    vec3 a = normalize(cross(beam, up));
    vec3 b = cross(beam, a);
    return normalize(beam + ox * a + oy * b);
}

// Incidence angle in degrees from its cosine and squared sine.
FM_INLINE float incidence_deg(float c, float s2) { return fm_atan_pos(sqrt(s2), c) * 57.2957795f; }

// Material cell of a texture coordinate: as the exported MDL's cell_weight(), the cell
// index of uv * n clamped to the grid (row along v, column along u).
FM_INLINE uint cell_of(float u, float v, uint n) {
    int cx = clamp(int(floor(u * float(n))), 0, int(n) - 1);
    int cy = clamp(int(floor(v * float(n))), 0, int(n) - 1);
    return uint(cy) * n + uint(cx);
}

#endif
