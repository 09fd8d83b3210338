#!/usr/bin/env python3
"""Writes the shape-key scene that sequences/shapekeys.toml plays (tools/bake-assets.sh runs it).

A glTF 2 file with its buffer beside it: a sphere of radius 0.5 with four morph targets, whose
node bounces while the weights squash it on landing, stretch it on take-off and back into the
air, ripple it and twist it, in a 2-second loop. Everything is computed here; no data is read.
Usage: shapekeys.py OUT.gltf
"""
import json
import math
import os
import struct
import sys

RINGS, SEGMENTS = 48, 96
RADIUS = 0.5
PERIOD = 2.0  # seconds: two bounces
KEYS_PER_SECOND = 24
HEIGHT = 0.6  # of a bounce's apex above the ground


def sphere():
    """Positions (poles shared, no seam) and triangles of a UV sphere around the origin."""
    points = [(0.0, RADIUS, 0.0)]
    for j in range(1, RINGS):
        polar = math.pi * j / RINGS
        for i in range(SEGMENTS):
            azimuth = 2 * math.pi * i / SEGMENTS
            points.append((RADIUS * math.sin(polar) * math.cos(azimuth), RADIUS * math.cos(polar),
                           RADIUS * math.sin(polar) * math.sin(azimuth)))
    points.append((0.0, -RADIUS, 0.0))
    bottom = len(points) - 1

    def ring(j, i):
        return 1 + (j - 1) * SEGMENTS + i % SEGMENTS

    tris = []
    for i in range(SEGMENTS):
        tris.append((0, ring(1, i + 1), ring(1, i)))
        tris.append((bottom, ring(RINGS - 1, i), ring(RINGS - 1, i + 1)))
        for j in range(1, RINGS - 1):
            a, b = ring(j, i), ring(j, i + 1)
            c, d = ring(j + 1, i), ring(j + 1, i + 1)
            tris += [(a, b, d), (a, d, c)]
    return points, tris


def scaled_from_bottom(p, across, up):
    """Scales about the sphere's lowest point, so the shape keeps standing on the ground."""
    x, y, z = p
    return (x * across, -RADIUS + (y + RADIUS) * up, z * across)


def ripple(p):
    x, y, z = p
    azimuth = math.atan2(z, x)
    r = 1 + 0.12 * math.sin(6 * azimuth) * math.sin(math.pi * (y / RADIUS + 1) * 2)
    return (x * r, y * r, z * r)


def twist(p):
    x, y, z = p
    a = 1.2 * (y + RADIUS) / (2 * RADIUS)
    return (x * math.cos(a) - z * math.sin(a), y, x * math.sin(a) + z * math.cos(a))


def targets(points):
    shapes = [
        [scaled_from_bottom(p, 1.3, 0.55) for p in points],  # squash
        [scaled_from_bottom(p, 0.85, 1.35) for p in points],  # stretch
        [ripple(p) for p in points],
        [twist(p) for p in points],
    ]
    # glTF targets are displacements from the base.
    return [[(q[0] - p[0], q[1] - p[1], q[2] - p[2]) for p, q in zip(points, s)] for s in shapes]


def animation():
    """Key times, node heights and the four weights at each key."""
    times, heights, weights = [], [], []
    count = int(PERIOD * KEYS_PER_SECOND)
    for k in range(count + 1):
        t = PERIOD * k / count
        u = (t % 1.0) if k < count else 1.0  # phase in the bounce
        air = 4 * u * (1 - u)  # 0 on the ground, 1 at the apex
        contact = max(0.0, 1 - air / 0.25)  # only near the ground
        squash = contact * (1 if u < 0.06 or u > 0.94 else 0.4)
        stretch = max(0.0, 1 - abs(air - 0.35) / 0.3) * 0.8
        second = 1.0 if t >= 1.0 else 0.0
        rippled = second * math.sin(math.pi * (t - 1.0)) ** 2
        twisted = math.sin(2 * math.pi * t / PERIOD) ** 2
        times.append(t)
        heights.append(HEIGHT * air)
        weights.append((squash, stretch, rippled, twisted))
    return times, heights, weights


class Buffer:
    def __init__(self):
        self.data = bytearray()
        self.views, self.accessors = [], []

    def add(self, fmt, values, gltf_type, component, count, bounds=None):
        while len(self.data) % 4:
            self.data.append(0)
        self.views.append({"buffer": 0, "byteOffset": len(self.data),
                           "byteLength": struct.calcsize("<" + fmt * len(values))})
        self.data += struct.pack("<" + fmt * len(values), *values)
        accessor = {"bufferView": len(self.views) - 1, "componentType": component,
                    "count": count, "type": gltf_type}
        if bounds:
            accessor["min"], accessor["max"] = bounds
        self.accessors.append(accessor)
        return len(self.accessors) - 1

    def vec3(self, rows):
        flat = [c for r in rows for c in r]
        lo = [min(r[i] for r in rows) for i in range(3)]
        hi = [max(r[i] for r in rows) for i in range(3)]
        return self.add("f", flat, "VEC3", 5126, len(rows), (lo, hi))

    def scalars(self, values, bounds=False):
        b = ([min(values)], [max(values)]) if bounds else None
        return self.add("f", values, "SCALAR", 5126, len(values), b)


def main():
    if len(sys.argv) != 2:
        sys.exit("usage: shapekeys.py OUT.gltf")
    out = sys.argv[1]
    points, tris = sphere()
    buf = Buffer()
    position = buf.vec3(points)
    target_ids = [buf.vec3(t) for t in targets(points)]
    indices = buf.add("I", [i for t in tris for i in t], "SCALAR", 5125, 3 * len(tris))
    times, heights, weights = animation()
    key_times = buf.scalars(times, bounds=True)
    translations = buf.vec3([(0.0, RADIUS + h, 0.0) for h in heights])
    weight_values = buf.scalars([w for ws in weights for w in ws])
    names = ["squash", "stretch", "ripple", "twist"]
    bin_name = os.path.splitext(os.path.basename(out))[0] + ".bin"
    gltf = {
        "asset": {"version": "2.0", "generator": "deformray sequences/sources/shapekeys.py"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"name": "blob", "mesh": 0, "translation": [0.0, RADIUS, 0.0]}],
        "meshes": [{"name": "blob", "weights": [0.0] * 4, "extras": {"targetNames": names},
                    "primitives": [{"attributes": {"POSITION": position}, "indices": indices,
                                    "targets": [{"POSITION": t} for t in target_ids]}]}],
        "animations": [{
            "name": "bounce",
            "channels": [{"sampler": 0, "target": {"node": 0, "path": "translation"}},
                         {"sampler": 1, "target": {"node": 0, "path": "weights"}}],
            "samplers": [{"input": key_times, "output": translations, "interpolation": "LINEAR"},
                         {"input": key_times, "output": weight_values,
                          "interpolation": "LINEAR"}],
        }],
        "buffers": [{"byteLength": len(buf.data), "uri": bin_name}],
        "bufferViews": buf.views,
        "accessors": buf.accessors,
    }
    directory = os.path.dirname(out) or "."
    with open(os.path.join(directory, bin_name), "wb") as f:
        f.write(buf.data)
    # The .gltf last and renamed into place: bake-assets.sh takes a present .gltf as done.
    with open(out + ".tmp", "w") as f:
        json.dump(gltf, f, indent=1)
    os.replace(out + ".tmp", out)


if __name__ == "__main__":
    main()
