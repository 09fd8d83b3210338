#pragma once
// Watertight ray/triangle intersection (Woop, Benthin and Wald, JCGT 2013): the ray is sheared so
// that it runs along +z, and the three 2D edge functions decide inside/outside. A point on a shared
// edge is claimed by both triangles' edge functions consistently, so meshes have no cracks.
#include <cmath>
#include <glm/glm.hpp>

#include "geom/ray.h"

namespace dr {

// Per-ray constants of the watertight test, computed once per ray.
struct ShearedRay {
    int kx, ky, kz;
    float sx, sy, sz;
    glm::vec3 origin;
    float tmin;

    explicit ShearedRay(const Ray& ray) : origin(ray.origin), tmin(ray.tmin) {
        glm::vec3 a = glm::abs(ray.dir);
        kz = (a.x >= a.y && a.x >= a.z) ? 0 : (a.y >= a.z ? 1 : 2);
        kx = (kz + 1) % 3;
        ky = (kx + 1) % 3;
        if (ray.dir[kz] < 0.f) std::swap(kx, ky);  // keeps the winding of the edge functions
        sx = ray.dir[kx] / ray.dir[kz];
        sy = ray.dir[ky] / ray.dir[kz];
        sz = 1.f / ray.dir[kz];
    }
};

struct TriangleHit {
    float t, u, v;
};

// Returns true and fills `out` when the ray hits the triangle at tmin < t <= tmax. Degenerate
// (zero-area) triangles have a zero determinant and are never hit.
inline bool intersect_triangle(const ShearedRay& r, const glm::vec3& p0, const glm::vec3& p1,
                               const glm::vec3& p2, float tmax, TriangleHit& out) {
    const glm::vec3 a = p0 - r.origin, b = p1 - r.origin, c = p2 - r.origin;
    const float ax = a[r.kx] - r.sx * a[r.kz], ay = a[r.ky] - r.sy * a[r.kz];
    const float bx = b[r.kx] - r.sx * b[r.kz], by = b[r.ky] - r.sy * b[r.kz];
    const float cx = c[r.kx] - r.sx * c[r.kz], cy = c[r.ky] - r.sy * c[r.kz];
    float u = cx * by - cy * bx;
    float v = ax * cy - ay * cx;
    float w = bx * ay - by * ax;
    // An edge function of exactly zero is recomputed in double so that a ray through a shared
    // edge or vertex is decided the same way for both neighbours.
    if (u == 0.f || v == 0.f || w == 0.f) {
        u = float(double(cx) * double(by) - double(cy) * double(bx));
        v = float(double(ax) * double(cy) - double(ay) * double(cx));
        w = float(double(bx) * double(ay) - double(by) * double(ax));
    }
    if ((u < 0.f || v < 0.f || w < 0.f) && (u > 0.f || v > 0.f || w > 0.f)) return false;
    const float det = u + v + w;
    if (det == 0.f) return false;
    const float az = r.sz * a[r.kz], bz = r.sz * b[r.kz], cz = r.sz * c[r.kz];
    const float t_scaled = u * az + v * bz + w * cz;
    // Accept on the divided t alone, so that the decision for a triangle never depends on how
    // far the search has shrunk tmax by then (a tree and brute force must agree exactly).
    const float inv = 1.f / det;
    out.t = t_scaled * inv;
    if (!(out.t > r.tmin && out.t <= tmax)) return false;
    out.u = v * inv;
    out.v = w * inv;
    return true;
}

}  // namespace dr
