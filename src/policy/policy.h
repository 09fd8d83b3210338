#pragma once
// Rebuild policies: when a refit tree is thrown away and built again. A policy is a set of rules
// joined by '+'; the tree is rebuilt when any rule says so. Rules that look at the tree itself
// (volume, sah) measure it after this frame's refit, against its value right after the last build.
#include <cstdint>
#include <string>
#include <vector>

namespace dr {

struct PolicyRule {
    enum class Kind { refit, rebuild, every, volume, sah };
    Kind kind;
    double param = 0;  // N for every, G for volume and sah
};

// What a rule sees about one tree on one frame.
struct TreeHistory {
    uint32_t frames_since_build = 0;  // this frame's number minus the last build's
    double volume_ratio = 1;          // summed node volume now / at the last build
    double sah_ratio = 1;             // SAH cost now / at the last build
};

class RebuildPolicy {
  public:
    // Parses `refit`, `rebuild`, `every:N`, `volume:G`, `sah:G` and '+'-joined combinations.
    // Throws InputError, e.g. "volume:abc: expected a number greater than 1".
    static RebuildPolicy parse(const std::string& spelling);

    const std::string& spelling() const { return spelling_; }
    // Decided before refitting: rebuild outright (rebuild, every:N).
    bool rebuild_before_refit(const TreeHistory& h) const;
    // Decided after this frame's refit, from the refit tree's metrics (volume:G, sah:G).
    bool rebuild_after_refit(const TreeHistory& h) const;
    // True when some rule needs the tree's metrics after refit.
    bool measures_tree() const;
    const std::vector<PolicyRule>& rules() const { return rules_; }

  private:
    std::string spelling_;
    std::vector<PolicyRule> rules_;
};

// Parses a comma-separated list of policies (the sweep's --policies).
std::vector<RebuildPolicy> parse_policy_list(const std::string& list);

}  // namespace dr
