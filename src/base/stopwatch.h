#pragma once
#include <algorithm>
#include <chrono>
#include <ctime>
#include <vector>

namespace dr {

// What every Stopwatch reads. Wall time by default. The process's CPU time (all its threads) is
// the choice on a shared machine: other processes' load stretches wall time but barely moves it,
// so policy comparisons (and auto's own measurements) stay steady.
enum class MeasureClock { wall, process_cpu };

inline MeasureClock& measure_clock() {
    static MeasureClock clock = MeasureClock::wall;
    return clock;
}

inline double clock_now_ms() {
    if (measure_clock() == MeasureClock::process_cpu) {
        timespec ts{};
        clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
        return ts.tv_sec * 1e3 + ts.tv_nsec * 1e-6;
    }
    return std::chrono::duration<double, std::milli>(
               std::chrono::steady_clock::now().time_since_epoch())
        .count();
}

class Stopwatch {
  public:
    Stopwatch() : start_(clock_now_ms()) {}
    double ms() const { return clock_now_ms() - start_; }

  private:
    double start_;
};

// The median of a non-empty sample (the mean of the middle two for an even count).
inline double median(std::vector<double> v) {
    std::sort(v.begin(), v.end());
    const size_t n = v.size();
    return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

}  // namespace dr
