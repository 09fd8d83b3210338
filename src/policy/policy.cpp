#include "policy/policy.h"

#include <charconv>
#include <cmath>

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

PolicyRule parse_rule(const std::string& rule) {
    using K = PolicyRule::Kind;
    if (rule == "refit") return {K::refit};
    if (rule == "rebuild") return {K::rebuild};
    if (rule == "auto") return {K::cost};
    const size_t colon = rule.find(':');
    const std::string name = rule.substr(0, colon);
    const std::string arg = colon == std::string::npos ? "" : rule.substr(colon + 1);
    if (name == "every") {
        const double n =
            parse_number(rule, arg, 0, "a whole number of frames, at least 1 (every:N)");
        if (n != std::floor(n) || n > 1e9)
            throw InputError("policy '" + rule +
                             "': expected a whole number of frames, at least 1 (every:N)");
        return {K::every, n};
    }
    if (name == "temporal") {
        const double k =
            parse_number(rule, arg, 0, "a whole number of frames, at least 1 (temporal:K)");
        if (k != std::floor(k) || k > 1e9)
            throw InputError("policy '" + rule +
                             "': expected a whole number of frames, at least 1 (temporal:K)");
        return {K::temporal, k};
    }
    if (name == "volume")
        return {K::volume, parse_number(rule, arg, 1, "a number greater than 1 (volume:G)")};
    if (name == "sah")
        return {K::sah, parse_number(rule, arg, 1, "a number greater than 1 (sah:G)")};
    throw InputError("policy '" + rule +
                     "': unknown; expected refit, rebuild, every:N, volume:G, sah:G, auto or "
                     "temporal:K, joined by '+'");
}

}  // namespace

RebuildPolicy RebuildPolicy::parse(const std::string& spelling) {
    RebuildPolicy p;
    p.spelling_ = spelling;
    size_t start = 0;
    for (;;) {
        const size_t plus = spelling.find('+', start);
        const std::string rule =
            spelling.substr(start, plus == std::string::npos ? plus : plus - start);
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
        if (r.kind == PolicyRule::Kind::cost && h.cost.lost_ms > h.cost.build_ms) return true;
    }
    return false;
}

bool RebuildPolicy::rebuild_after_refit(const TreeHistory& h) const {
    for (const PolicyRule& r : rules_) {
        if (r.kind == PolicyRule::Kind::volume && h.volume_ratio > r.param) return true;
        if (r.kind == PolicyRule::Kind::sah && h.sah_ratio > r.param) return true;
    }
    return false;
}

bool RebuildPolicy::measures_tree() const {
    for (const PolicyRule& r : rules_)
        if (r.kind == PolicyRule::Kind::volume || r.kind == PolicyRule::Kind::sah) return true;
    return false;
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
