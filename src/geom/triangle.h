#pragma once
// Watertight ray/triangle intersection (Woop, Benthin and Wald, JCGT 2013): the ray is sheared so
// that it runs along +z, and the three 2D edge functions decide inside/outside. A point on a shared
// edge is claimed by both triangles' edge functions consistently, so meshes have no cracks.
#include <cmath>
#include <glm/glm.hpp>

#include "geom/ray.h"

namespace dr {

// The functions below have internal linkage: the trace kernels compile them once per instruction
// set (trace/kernels.h), and an inline function with external linkage is one symbol for all
// translation units, of whichever instruction set the linker happens to keep.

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

// Zero area in exact arithmetic. Differences of floats of similar magnitude and their products
// are exact in double, so this cross product is zero exactly when the triangle is degenerate,
// where a float determinant can be left non-zero by rounding.
static inline bool degenerate(const glm::vec3& p0, const glm::vec3& p1, const glm::vec3& p2) {
    const glm::dvec3 e1 = glm::dvec3(p1) - glm::dvec3(p0), e2 = glm::dvec3(p2) - glm::dvec3(p0);
    const glm::dvec3 n = glm::cross(e1, e2);
    return n.x == 0.0 && n.y == 0.0 && n.z == 0.0;
}

namespace detail {

// The sign test and distance from the three edge functions. The determinant and distance are
// formed in double: their float products overflow for coordinates beyond about 1e12, while
// double costs no more on the scalar path.
static inline bool finish_hit(double u, double v, double w, double az, double bz, double cz,
                              const ShearedRay& r, float tmax, TriangleHit& out) {
    if ((u < 0 || v < 0 || w < 0) && (u > 0 || v > 0 || w > 0)) return false;
    const double det = u + v + w;
    if (det == 0) return false;
    const double inv = 1.0 / det;
    // Accept on the t rounded to float alone, so that the decision for a triangle never depends
    // on how far the search has shrunk tmax by then (a tree and brute force must agree exactly).
    out.t = float((u * az + v * bz + w * cz) * inv);
    if (!(out.t > r.tmin && out.t <= tmax) || !std::isfinite(out.t)) return false;
    out.u = float(v * inv);
    out.v = float(w * inv);
    return true;
}

}  // namespace detail

// Returns true and fills `out` when the ray hits the triangle at tmin < t <= tmax (t finite).
// Degenerate (zero-area) triangles are never hit.
static inline bool intersect_triangle(const ShearedRay& r, const glm::vec3& p0, const glm::vec3& p1,
                                      const glm::vec3& p2, float tmax, TriangleHit& out) {
    const glm::vec3 a = p0 - r.origin, b = p1 - r.origin, c = p2 - r.origin;
    const float ax = a[r.kx] - r.sx * a[r.kz], ay = a[r.ky] - r.sy * a[r.kz];
    const float bx = b[r.kx] - r.sx * b[r.kz], by = b[r.ky] - r.sy * b[r.kz];
    const float cx = c[r.kx] - r.sx * c[r.kz], cy = c[r.ky] - r.sy * c[r.kz];
    const float u = cx * by - cy * bx;
    const float v = ax * cy - ay * cx;
    const float w = bx * ay - by * ax;
    const float az = r.sz * a[r.kz], bz = r.sz * b[r.kz], cz = r.sz * c[r.kz];
    bool hit;
    if (u == 0.f || v == 0.f || w == 0.f) {
        // An edge function of exactly zero (a ray through a shared edge or vertex, or one that
        // underflowed) is decided in double, the same way for both neighbours of the edge.
        const double du = double(cx) * by - double(cy) * bx;
        const double dv = double(ax) * cy - double(ay) * cx;
        const double dw = double(bx) * ay - double(by) * ax;
        hit = detail::finish_hit(du, dv, dw, az, bz, cz, r, tmax, out);
    } else {
        hit = detail::finish_hit(u, v, w, az, bz, cz, r, tmax, out);
    }
    return hit && !degenerate(p0, p1, p2);
}

}  // namespace dr
