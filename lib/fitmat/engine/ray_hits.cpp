#include <fitmat/engine/ray_hits.h>

#include <glm/geometric.hpp>

namespace fitmat {

void hit_mesh(const std::vector<kernel::Triangle> &mesh, glm::vec3 o, int n, RayHits &h) {
    float *__restrict ht = h.t.data(), *__restrict hu = h.u.data(), *__restrict hv = h.v.data();
    float *__restrict hc = h.cos_theta.data(), *__restrict hs = h.sin2_theta.data();
    std::uint32_t *__restrict hf = h.surface.data();
    const float *__restrict dx = h.dx.data(), *__restrict dy = h.dy.data(), *__restrict dz = h.dz.data();
    const kernel::MeshHit none = kernel::no_hit();
    #pragma omp simd
    for (int s = 0; s < n; ++s) {
        ht[s] = none.t, hu[s] = none.u, hv[s] = none.v, hc[s] = none.cos_theta, hs[s] = none.sin2_theta, hf[s] = none.surface;
    }
    for (const kernel::Triangle &tri : mesh) {
        const glm::vec3 e1(tri.e1_du), e2(tri.e2_du), p0(tri.p0_u0);
        const glm::vec3 tv = o - p0, qv = glm::cross(tv, e1), nrm = glm::normalize(glm::cross(e1, e2));
        const float eps = 1e-6f;
        const std::uint32_t surface = std::uint32_t(tri.v_terms.w);
        const float u0 = tri.p0_u0.w, u1 = tri.e1_du.w, u2 = tri.e2_du.w, v0 = tri.v_terms.x, v1 = tri.v_terms.y, v2 = tri.v_terms.z;
        const float e1x = e1.x, e1y = e1.y, e1z = e1.z, e2x = e2.x, e2y = e2.y, e2z = e2.z, tvx = tv.x, tvy = tv.y, tvz = tv.z;
        const float qvx = qv.x, qvy = qv.y, qvz = qv.z, nx = nrm.x, ny = nrm.y, nz = nrm.z;
        #pragma omp simd
        for (int s = 0; s < n; ++s) {
            // glm's cross and dot, written out in their order of operations.
            const float x = dx[s], y = dy[s], z = dz[s];
            const float pvx = y * e2z - e2y * z, pvy = z * e2x - e2z * x, pvz = x * e2y - e2x * y;   // cross(d, e2)
            const float det = e1x * pvx + e1y * pvy + e1z * pvz;
            const float inv = 1.0f / det;
            const float b1 = (tvx * pvx + tvy * pvy + tvz * pvz) * inv;
            const float b2 = (x * qvx + y * qvy + z * qvz) * inv;
            const float t = (e2x * qvx + e2y * qvy + e2z * qvz) * inv;
            // Every test, without short-circuits (they would branch).
            const bool ok = !(det < 1e-12f) & !((b1 < -eps) | (b1 > 1.0f + eps)) & !((b2 < -eps) | (b1 + b2 > 1.0f + eps)) &
                            !((t <= 0.0f) | ((ht[s] >= 0.0f) & (t >= ht[s])));
            const float ndx = ny * z - y * nz, ndy = nz * x - z * nx, ndz = nx * y - x * ny;   // cross(nrm, d)
            const float cos_theta = glm::clamp(-(nx * x + ny * y + nz * z), 0.0f, 1.0f);
            const float sin2_theta = glm::min(ndx * ndx + ndy * ndy + ndz * ndz, 1.0f);
            const float u = u0 + b1 * u1 + b2 * u2, v = v0 + b1 * v1 + b2 * v2;
            ht[s] = ok ? t : ht[s];
            hu[s] = ok ? u : hu[s];
            hv[s] = ok ? v : hv[s];
            hc[s] = ok ? cos_theta : hc[s];
            hs[s] = ok ? sin2_theta : hs[s];
            hf[s] = ok ? surface : hf[s];
        }
    }
}

} // namespace fitmat
