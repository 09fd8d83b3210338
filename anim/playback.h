#pragma once
// How a recorded clip maps onto sequence time: clip time = start + rate * t, wrapped into
// [start, end) when looping, held at the ends otherwise.
#include <algorithm>
#include <cmath>

namespace dr::anim {

struct Playback {
    float start = 0.f;  // clip seconds
    float end = -1.f;   // clip seconds; negative = the clip's own end
    float rate = 1.f;   // clip seconds per sequence second
    bool loop = true;

    float clip_time(float t, float clip_duration) const {
        const float e = end < 0.f ? clip_duration : std::min(end, clip_duration);
        const float span = e - start;
        float c = start + rate * t;
        if (span <= 0.f) return start;
        if (loop) return start + (c - start) - span * std::floor((c - start) / span);
        return std::clamp(c, start, e);
    }
};

// The segment of sorted key times around `time`: keys[i] <= time < keys[i+1], with the blend
// weight of keys[i+1]; clamped at both ends.
struct KeySpan {
    size_t i = 0;
    float w = 0.f;
};
template <class Times>
KeySpan find_span(const Times& times, float time) {
    const size_t n = times.size();
    if (n <= 1 || time <= times[0]) return {0, 0.f};
    if (time >= times[n - 1]) return {n - 1, 0.f};
    const size_t hi = size_t(std::upper_bound(times.begin(), times.end(), time) - times.begin());
    const size_t lo = hi - 1;
    const float dt = times[hi] - times[lo];
    return {lo, dt > 0.f ? (time - times[lo]) / dt : 0.f};
}

}  // namespace dr::anim
