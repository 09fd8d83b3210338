#include "policy/policy.h"

#include <algorithm>
#include <charconv>
#include <cmath>

#include "bvh/subtree_rebuild.h"
#include "geom/mesh.h"

namespace dr {

namespace {

double parse_number(const std::string& rule, const std::string& text, double above,
                    const char* expected) {
    double v = 0;
    const char* end = text.data() + text.size();
    auto [ptr, ec] = std::from_chars(text.data(), end, v);
    if (text.empty() || ec != std::errc() || ptr != end || !std::isfinite(v) || v <= above)
        throw InputError("policy '" + rule + "': expected " + expected);
    return v;
}

// A whole number of frames, at least 1, for the rule spelled `form` (every:N, temporal:K).
double parse_frames(const std::string& rule, const std::string& text, const std::string& form) {
    const std::string expected = "a whole number of frames, at least 1 (" + form + ")";
    const double n = parse_number(rule, text, 0, expected.c_str());
    if (n != std::floor(n) || n > 1e9)
        throw InputError("policy '" + rule + "': expected " + expected);
    return n;
}

PolicyRule parse_rule(const std::string& rule) {
    using K = PolicyRule::Kind;
    if (rule == "refit") return {K::refit};
    if (rule == "rebuild") return {K::rebuild};
    if (rule == "auto") return {K::cost};
    const size_t colon = rule.find(':');
    const std::string name = rule.substr(0, colon);
    const std::string arg = colon == std::string::npos ? "" : rule.substr(colon + 1);
    if (name == "every") return {K::every, parse_frames(rule, arg, "every:N")};
    if (name == "temporal") return {K::temporal, parse_frames(rule, arg, "temporal:K")};
    if (name == "volume")
        return {K::volume, parse_number(rule, arg, 1, "a number greater than 1 (volume:G)")};
    if (name == "sah")
        return {K::sah, parse_number(rule, arg, 1, "a number greater than 1 (sah:G)")};
    if (rule == "rotate") return {K::rotate};
    if (name == "partial")
        return {K::partial, parse_number(rule, arg, 1, "a number greater than 1 (partial:G)")};
    throw InputError("policy '" + rule +
                     "': unknown; expected refit, rebuild, every:N, volume:G, sah:G, auto, rotate, "
                     "partial:G or temporal:K, joined by '+'");
}

}  // namespace

RebuildPolicy RebuildPolicy::parse(const std::string& spelling) {
    RebuildPolicy p;
    p.spelling_ = spelling;
    const size_t at = spelling.rfind('@');
    if (at != std::string::npos) {
        try {
            p.builder_ = parse_split_strategy(spelling.substr(at + 1));
        } catch (const InputError& e) {
            throw InputError("policy '" + spelling + "': " + e.what());
        }
    }
    const std::string rules = spelling.substr(0, at);
    size_t start = 0;
    for (;;) {
        const size_t plus = rules.find('+', start);
        const std::string rule =
            rules.substr(start, plus == std::string::npos ? plus : plus - start);
        if (rule.empty()) throw InputError("policy '" + spelling + "': empty rule");
        p.rules_.push_back(parse_rule(rule));
        if (plus == std::string::npos) break;
        start = plus + 1;
    }
    return p;
}

bool RebuildPolicy::rebuild_before_refit(const TreeHistory& h) const {
    for (const PolicyRule& r : rules_) {
        if (r.kind == PolicyRule::Kind::rebuild) return true;
        if (r.kind == PolicyRule::Kind::every && h.frames_since_build >= r.param) return true;
        if (r.kind == PolicyRule::Kind::temporal && h.frames_since_build >= r.param) return true;
        if (r.kind == PolicyRule::Kind::cost && auto_rebuilds(h)) return true;
    }
    return false;
}

// Once the loss exceeds the build's expected time, and only if the frames left can repay it: a
// kept tree goes on losing at least its current rate, 2 * lost / T a frame, on each of them,
// which a new tree would save.
bool RebuildPolicy::auto_rebuilds(const TreeHistory& h) const {
    const double build = expected_build_ms(h);
    if (!(h.cost.lost_ms > build)) return false;
    if (h.frames_left == ~0u || h.frames_since_build == 0) return true;
    const double rate = 2 * h.cost.lost_ms / h.frames_since_build;
    return rate * (double(h.frames_left) + 1) > build;
}

bool RebuildPolicy::rebuild_after_refit(const TreeHistory& h) const {
    for (const PolicyRule& r : rules_) {
        if (r.kind == PolicyRule::Kind::volume && h.volume_ratio > r.param) return true;
        if (r.kind == PolicyRule::Kind::sah && h.sah_ratio > r.param) return true;
    }
    return false;
}

bool RebuildPolicy::has(PolicyRule::Kind kind) const {
    for (const PolicyRule& r : rules_)
        if (r.kind == kind) return true;
    return false;
}

bool RebuildPolicy::measures_tree() const {
    return has(PolicyRule::Kind::volume) || has(PolicyRule::Kind::sah);
}

namespace {

// A repair's time before its first use, as a share of a SAH build of the same tree: rotations
// took 0.15-0.21, subtree rebuilds over an eighth of the triangles about 0.2, on the
// million-triangle sequences (docs/performance.md).
constexpr double kRepairTrialBuilds = 0.2;
// The subtree rebuilds auto makes: past the growth factor the sweeps measured best, over at most
// an eighth of the triangles a frame.
constexpr double kAutoPartialGrowth = 1.5;
constexpr double kAutoPartialShare = 0.125;

}  // namespace

// Auto repairs a tree only once it is halfway to its rebuild (its loss past half the expected
// build time): a tree that holds gains little from a repair. A repair made every frame must also
// cost less per frame than rebuilding the tree more often would (auto_rebuild's per-frame
// figure), and less than the tree's whole render time, or it cannot pay.
bool RebuildPolicy::auto_repairs(const TreeHistory& h, const RepairRecord& repair) const {
    if (!has(PolicyRule::Kind::cost) || !h.cost.degraded ||
        2 * h.cost.lost_ms <= expected_build_ms(h))
        return false;
    const double sah_ms = h.learned.sah.ms >= 0 ? h.learned.sah.ms : h.cost.build_ms;
    const double limit = std::min(h.learned.share_ms, auto_rebuild(h).per_frame_ms);
    return repair.pays(kRepairTrialBuilds * sah_ms, limit);
}

bool RebuildPolicy::rotates(const TreeHistory& h) const {
    return has(PolicyRule::Kind::rotate) || auto_repairs(h, h.learned.rotate);
}

// Several partial rules: the smallest growth wins, since it rebuilds whatever the others would.
double RebuildPolicy::partial_growth(const TreeHistory& h) const {
    double growth = 0;
    for (const PolicyRule& r : rules_)
        if (r.kind == PolicyRule::Kind::partial && (growth == 0 || r.param < growth))
            growth = r.param;
    if (growth == 0 && auto_repairs(h, h.learned.partial)) growth = kAutoPartialGrowth;
    return growth;
}

double RebuildPolicy::partial_share(const TreeHistory&) const {
    return has(PolicyRule::Kind::partial) ? SubtreeQuality{}.max_share : kAutoPartialShare;
}

namespace {

// A fast tree's extra traversal work over a SAH tree of the same frame: lbvh's SAH cost is
// about 1.10x, and its primary rays trace 4-8% slower on a million triangles
// (docs/performance.md). Trees of one builder at other frames cannot measure it: their work
// changes with the animation.
constexpr double kFastTreeExtraWork = 0.06;

// Until a temporal build has been measured: it takes about this many SAH builds per sampled
// frame (posing the frames ahead included), and its tree degrades at this share of the rate of a
// tree built for its own frame (both measured on twist, docs/performance.md). The priors decide
// whether it is tried at all: a trial costs several builds.
constexpr double kTemporalBuildsPerSample = 0.8;
constexpr double kTemporalDegradation = 0.4;
// Its window stays within these frames: a window of one frame is an ordinary build, and a long
// one samples the frames too sparsely (kTemporalSamples) to bound them well.
constexpr uint32_t kMinTemporalWindow = 2, kMaxTemporalWindow = 32;

// The degradation (loss a * T^2 / 2 over T frames) of the tree kept now, from its own loss so
// far; negative when it has lost nothing yet.
double current_degradation(const TreeHistory& h) {
    const double t = h.frames_since_build;
    return h.cost.lost_ms > 0 && t > 0 ? 2 * h.cost.lost_ms / (t * t) : -1;
}

// That of a tree built for its own frame: the current tree's if it is one, else the last kept.
double degradation(const TreeHistory& h) {
    const double now = current_degradation(h);
    return now >= 0 && !h.built_ahead ? now : h.learned.degradation;
}

// That of a temporal tree: measured on one, else the prior.
double temporal_degradation(const TreeHistory& h) {
    const double now = current_degradation(h);
    if (now >= 0 && h.built_ahead) return now;
    if (h.learned.temporal_degradation >= 0) return h.learned.temporal_degradation;
    return kTemporalDegradation * degradation(h);
}

// A build measured once is trusted only up to its guess: the first build with a builder also
// faults in its memory.
double build_ms(const BuildRecord& r, double guess) {
    if (r.trusted() || guess < 0) return r.ms;
    return r.builds > 0 ? std::min(r.ms, guess) : guess;
}

// A fast build untrusted yet is assumed to take at most a quarter of the sequence builder's.
double fast_build_ms(const AutoRecord& r) {
    return build_ms(r.fast, r.sah.ms < 0 ? -1 : r.sah.ms / 4);
}

double temporal_build_ms(const AutoRecord& r) {
    return build_ms(r.temporal,
                    r.sah.ms < 0 ? -1 : kTemporalBuildsPerSample * kTemporalSamples * r.sah.ms);
}

// Per frame, a tree rebuilt every T frames at B ms whose loss grows as a T^2 / 2 costs
// B / T + a T / 2.
double per_frame(double build, double a, double frames) {
    return build / frames + a * frames / 2;
}

}  // namespace

// With the threshold rule (rebuild once the loss exceeds the build time B), a tree whose loss
// grows as a T^2 / 2 is kept T = sqrt(2 B / a) frames and costs (B + B) / T = sqrt(2 a B) per
// frame. The fast tree also renders slower than a SAH tree every frame, by its extra work's share
// of the tree's render time. A temporal tree is built for the interval its own degradation
// allows, within the window limits.
AutoRebuild RebuildPolicy::auto_rebuild(const TreeHistory& h) const {
    const AutoRecord& r = h.learned;
    AutoRebuild choice{AutoRebuild::Kind::sequence, 0, r.sah.ms, 0};
    const double a = degradation(h);
    if (!has(PolicyRule::Kind::cost) || r.sah.ms < 0 || a <= 0) return choice;
    choice.per_frame_ms = std::sqrt(2 * a * r.sah.ms);
    if (h.sequence_builder != SplitStrategy::sah) return choice;
    const double fast = std::sqrt(2 * a * fast_build_ms(r)) + kFastTreeExtraWork * r.share_ms;
    if (fast < choice.per_frame_ms) choice = {AutoRebuild::Kind::fast, 0, fast_build_ms(r), fast};
    const double at = temporal_degradation(h), bt = temporal_build_ms(r);
    if (!h.sees_ahead || at <= 0) return choice;
    const double window = std::clamp(std::round(std::sqrt(2 * bt / at)), double(kMinTemporalWindow),
                                     double(kMaxTemporalWindow));
    if (const double t = per_frame(bt, at, window); t < choice.per_frame_ms)
        choice = {AutoRebuild::Kind::temporal, uint32_t(window), bt, t};
    return choice;
}

SplitStrategy RebuildPolicy::rebuild_builder(const TreeHistory& h,
                                             SplitStrategy sequence_builder) const {
    if (builder_) return *builder_;
    TreeHistory with = h;
    with.sequence_builder = sequence_builder;
    return auto_rebuild(with).kind == AutoRebuild::Kind::fast ? SplitStrategy::lbvh
                                                              : sequence_builder;
}

double RebuildPolicy::expected_build_ms(const TreeHistory& h) const {
    const double ms = !builder_                          ? auto_rebuild(h).build_ms
                      : *builder_ == SplitStrategy::lbvh ? fast_build_ms(h.learned)
                                                         : h.learned.sah.ms;
    return ms >= 0 ? ms : h.cost.build_ms;
}

uint32_t RebuildPolicy::rebuild_window(const TreeHistory& h) const {
    if (!h.sees_ahead) return 0;
    if (const uint32_t k = temporal_window()) return k;
    if (builder_) return 0;
    const AutoRebuild choice = auto_rebuild(h);
    return choice.kind == AutoRebuild::Kind::temporal ? choice.window : 0;
}

bool RebuildPolicy::looks_ahead() const {
    return has(PolicyRule::Kind::temporal) || has(PolicyRule::Kind::cost);
}

uint32_t RebuildPolicy::temporal_window() const {
    for (const PolicyRule& r : rules_)
        if (r.kind == PolicyRule::Kind::temporal) return uint32_t(r.param);
    return 0;
}

void TreeCost::on_render(double render_ms, double tree_work, double frame_work) {
    if (baseline_work < 0) {
        baseline_work = tree_work;
        return;
    }
    // tree_work > baseline_work >= 0 makes frame_work, which includes it, positive.
    if (degraded && tree_work > baseline_work)
        lost_ms += render_ms * (tree_work - baseline_work) / frame_work;
}

std::vector<RebuildPolicy> parse_policy_list(const std::string& list) {
    std::vector<RebuildPolicy> out;
    size_t start = 0;
    for (;;) {
        const size_t comma = list.find(',', start);
        out.push_back(RebuildPolicy::parse(
            list.substr(start, comma == std::string::npos ? comma : comma - start)));
        if (comma == std::string::npos) break;
        start = comma + 1;
    }
    return out;
}

}  // namespace dr
