#pragma once
// Rebuild policies: when a refit tree is thrown away and built again, and how a refit tree is
// repaired in between. A policy is a set of rules joined by '+'; the tree is rebuilt when any rule
// says so. Rules that look at the tree itself (volume, sah) measure it after this frame's refit,
// against its value right after the last build. Repair rules (rotate, partial) act on every
// refit frame, before those measurements. A final `@builder` names the builder of the policy's
// full rebuilds, in place of the sequence's.
#include <algorithm>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "bvh/build.h"

namespace dr {

// Sampled frames per window of a tree built for the frames ahead, the build frame included,
// when the window is at least this long.
constexpr uint32_t kTemporalSamples = 4;

struct PolicyRule {
    enum class Kind { refit, rebuild, every, volume, sah, cost, rotate, partial, temporal };
    Kind kind;
    double param = 0;  // N for every, G for volume, sah and partial, K for temporal
};

// The measured costs that `auto` weighs, kept per tree: the cost model. A tree's lost time is
// the render time its own degradation has cost since its last build. A frame's render time is
// split among the trees by their shares of its traversal work (box and triangle tests per ray,
// counted inside each tree: a mesh tree's walks, and the top tree's for the rest), and a tree is
// charged the part of its share that is new since the frame after its build:
//     render_ms * (tree_work - baseline_work) / frame_work,
// only while `degraded`, and nothing when its work is at or below the baseline. The charges of
// one frame add up to at most its render time however many trees degrade; a tree doing all the
// frame's work is charged render_ms * (1 - baseline / work). Timer noise, or another tree's
// decay, adds nothing to a tree that holds.
struct TreeCost {
    double build_ms = 0;        // the last build's measured time
    double baseline_work = -1;  // this tree's tests per ray on the first frame after it
    double lost_ms = 0;         // render time lost to degradation since the last build
    // Whether the tree's boxes have changed since it was built. A tree that has not changed is
    // charged nothing, whatever its work did: another mesh moving in front of it changes that.
    bool degraded = true;
    void on_build(double ms) { *this = TreeCost{ms, -1, 0, true}; }
    // A frame rendered in `render_ms`: `tree_work` tests per ray inside this tree, of
    // `frame_work` in all.
    void on_render(double render_ms, double tree_work, double frame_work);
};

// A repair of refit trees (rotate, partial) as auto measured it on its last use: its time, and
// the render time it saves per frame, predicted from the drop in SAH cost it made on the tree's
// share of the frame.
struct RepairRecord {
    // A repair that did not pay is tried again only after this many builds: a tree's motion
    // changes over an animation, but each trial costs a repair's time.
    static constexpr uint32_t kRetryBuilds = 4;
    double ms = 0, saving_ms = 0;
    bool measured = false;
    uint32_t builds_since = 0;  // builds since it was last measured
    // Tried when never measured and its expected time, `trial_ms`, is below `limit_ms`; kept
    // while it saves more than it costs; retried after kRetryBuilds builds if it could pay at
    // all: if its measured time is below `limit_ms`.
    bool pays(double trial_ms, double limit_ms) const {
        if (!measured) return trial_ms < limit_ms;
        return saving_ms > ms || (builds_since >= kRetryBuilds && ms < limit_ms);
    }
    void on_use(double used_ms, double saved_ms) { *this = {used_ms, saved_ms, true, 0}; }
};

// A builder's measured build time for one tree. The first build with a builder also faults in its
// memory, so a single measurement overstates what the next builds cost: the least of the builds
// so far counts, and two builds make it trusted.
struct BuildRecord {
    double ms = -1;  // the least build time so far; negative: never built this way
    uint32_t builds = 0;
    void on_build(double build_ms) { ms = builds++ == 0 ? build_ms : std::min(ms, build_ms); }
    bool trusted() const { return builds >= 2; }
};

// What auto learns of one tree across its builds, to choose how to rebuild and repair it.
struct AutoRecord {
    // The sequence's builder (a SAH build), the fast one (lbvh), and the build for the frames
    // ahead (build_temporal.h), whose time includes posing those frames.
    BuildRecord sah, fast, temporal;
    // How fast the tree degrades: a kept tree loses about degradation * T^2 / 2 ms of render
    // time over T frames (its loss grows linearly per frame), measured on the last kept tree
    // built for its own frame; the same for the last kept tree built for the frames ahead
    // (negative: none kept yet).
    double degradation = 0;
    double temporal_degradation = -1;
    double share_ms = 0;  // the last frame's render time spent inside this tree
    RepairRecord rotate, partial;
};

// How auto would rebuild a tree now: with the sequence's builder, the fast one, or for the
// `window` frames ahead from this one; and what it expects that build to take.
struct AutoRebuild {
    enum class Kind { sequence, fast, temporal };
    Kind kind = Kind::sequence;
    uint32_t window = 0;   // frames a temporal build is for, this one included
    double build_ms = -1;  // negative: nothing measured yet
    // What keeping and rebuilding the tree this way costs per frame, build and lost render time
    // together; 0 when nothing is known of how the tree degrades.
    double per_frame_ms = 0;
};

// What a rule sees about one tree on one frame: a view of it that MaintainedTree::history makes.
struct TreeHistory {
    uint32_t frames_since_build = 0;  // this frame's number minus the last build's
    double volume_ratio = 1;          // summed node volume now / at the last build
    double sah_ratio = 1;             // SAH cost now / at the last build
    TreeCost cost;                    // for auto
    AutoRecord learned;               // for auto
    SplitStrategy sequence_builder = SplitStrategy::sah;  // what builds when no rule says
    bool sees_ahead = false;   // the tree can be built for the frames ahead (FutureBoxes)
    bool built_ahead = false;  // the tree now kept was built for the frames ahead
    // Frames still to render after this one; the most a uint32_t holds when not known.
    uint32_t frames_left = ~0u;
};

class RebuildPolicy {
  public:
    // Parses `refit`, `rebuild`, `every:N`, `volume:G`, `sah:G`, `auto`, `rotate`, `partial:G`,
    // `temporal:K` and '+'-joined combinations, optionally ending in `@midpoint`, `@sah` or
    // `@lbvh`. `auto` rebuilds before a frame once the render time lost since the last build
    // exceeds that build's measured time. `rotate` restructures the refit tree by rotations;
    // `partial:G` rebuilds the subtrees whose cost grew by more than G since they were built.
    // `temporal:K` builds a mesh's tree at the start of each window of K frames (windows start
    // at the sequence's first frame + m * K) for the frames of its window ahead
    // (bvh/build_temporal.h) and refits it within the window; a tree that cannot see the frames
    // ahead (the top tree, a mesh that does not move) is rebuilt every K frames.
    // Throws InputError, e.g. "volume:abc: expected a number greater than 1".
    static RebuildPolicy parse(const std::string& spelling);

    const std::string& spelling() const { return spelling_; }
    // Decided before refitting: rebuild outright (rebuild, every:N, auto).
    bool rebuild_before_refit(const TreeHistory& h) const;
    // Decided after this frame's refit, from the refit tree's metrics (volume:G, sah:G).
    bool rebuild_after_refit(const TreeHistory& h) const;
    // True when some rule needs the tree's metrics after refit.
    bool measures_tree() const;
    // The repairs of a refit tree this frame: rotations, and the growth factor past which
    // subtrees are rebuilt (0: none). Under auto, each repair while its last use paid
    // (RepairRecord); subtree rebuilds past a growth of 1.5.
    bool rotates(const TreeHistory& h) const;
    double partial_growth(const TreeHistory& h) const;
    // The share of the primitives one frame's subtree rebuilds may cover: a partial rule's
    // SubtreeQuality::max_share, or auto's smaller one.
    double partial_share(const TreeHistory& h) const;
    // The builder of a full rebuild that is not temporal: the one named after '@'; under auto
    // with a SAH sequence builder, the fast one when auto_rebuild says so; else the sequence's.
    SplitStrategy rebuild_builder(const TreeHistory& h, SplitStrategy sequence_builder) const;
    // What the rebuild that rebuild_builder picks is expected to take: auto rebuilds once the
    // lost time exceeds it. Its builder's least measured time (a fast build untrusted yet: at
    // most a quarter of the SAH build's); before anything is learned, the last build's time.
    double expected_build_ms(const TreeHistory& h) const;
    // The frames a full rebuild builds the tree for, this one included: 0 for an ordinary
    // build; under temporal:K, K (a window aligned to the sequence's first frame); under auto,
    // the window of a temporal build when that is the cheapest per frame (auto_rebuild).
    uint32_t rebuild_window(const TreeHistory& h) const;
    // How auto would rebuild the tree now (auto only; for any other policy, the sequence's
    // builder): the choice among the sequence's builder, the fast builder and a temporal build
    // that costs least per frame as measured (build time amortised over the interval the
    // degradation allows, plus the fast tree's extra render time).
    AutoRebuild auto_rebuild(const TreeHistory& h) const;
    const std::optional<SplitStrategy>& builder() const { return builder_; }
    const std::vector<PolicyRule>& rules() const { return rules_; }
    // K of the first temporal:K rule, 0 without one.
    uint32_t temporal_window() const;
    // Whether the policy may build trees for the frames ahead (temporal:K, auto): the frame
    // loop then hands the trees those frames (FutureBoxes).
    bool looks_ahead() const;

  private:
    bool has(PolicyRule::Kind kind) const;
    bool auto_repairs(const TreeHistory& h, const RepairRecord& repair) const;
    bool auto_rebuilds(const TreeHistory& h) const;

    std::string spelling_;
    std::vector<PolicyRule> rules_;
    std::optional<SplitStrategy> builder_;
};

// Parses a comma-separated list of policies (the sweep's --policies).
std::vector<RebuildPolicy> parse_policy_list(const std::string& list);

}  // namespace dr
