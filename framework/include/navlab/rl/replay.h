// Replay memory of transitions, sampled as windows of consecutive steps for
// sequence models (transformers, recurrent networks, frame stacks).
//
// Two sampling modes:
//   kFlat     (the paper's code) a window of L consecutive transitions at a
//             uniform offset over the whole memory; windows cross episode
//             ends, where only the bootstrap term is zeroed.
//   kEpisodic (DTQN) a uniformly chosen episode, then a uniform window start
//             inside it; episodes shorter than L are padded at the end and
//             the padding is masked out of the loss.
// Terminated and truncated are stored apart; whether a truncated step
// bootstraps is decided when sampling.
#ifndef NAVLAB_RL_REPLAY_H_
#define NAVLAB_RL_REPLAY_H_

#include <cstdint>
#include <deque>
#include <string_view>
#include <vector>

#include "navlab/agent.h"
#include "navlab/export.h"
#include "navlab/nn/tensor.h"
#include "navlab/random.h"
#include "navlab/state.h"

namespace navlab::rl {

enum class ReplayMode { kFlat, kEpisodic };

// A batch of B windows of L steps, batch-major (row b*L + t).
struct NAVLAB_API SequenceBatch {
  int batch = 0;
  int length = 0;
  nn::Matrix<float> obs;       // [B*L, obs_dim]  o_t
  nn::Matrix<float> next_obs;  // [B*L, obs_dim]  o_{t+1}
  std::vector<int> action;       // [B*L]
  std::vector<float> reward;     // [B*L]
  std::vector<float> bootstrap;  // [B*L] 1: the target uses o_{t+1}
  std::vector<float> mask;       // [B*L] 1: a real step, 0: padding
  // [B] 1: the window's first observation was acted on from an empty
  // context (Add's `starts_context`), so its first positions saw all the
  // history the agent had when it acted on them
  std::vector<uint8_t> starts_context;

  void Resize(int b, int l, int obs_dim);
};

class NAVLAB_API ReplayBuffer {
 public:
  ReplayBuffer(int capacity, int obs_dim);

  // Appends a transition (copied), evicting the oldest when full. A
  // terminated or truncated transition closes its episode. `starts_context`:
  // the agent acted on its observation from an empty acting context (an
  // episode start with the context cleared, or the first step of a trial).
  void Add(const Transition& transition, bool starts_context = false);
  // Closes the current episode even if its last transition was neither
  // terminated nor truncated (the runner stopped it).
  void EndEpisode();

  int size() const { return size_; }
  int capacity() const { return capacity_; }
  int obs_dim() const { return obs_dim_; }
  // Number of episodes with at least one stored transition.
  int num_episodes() const { return static_cast<int>(episodes_.size()); }

  // True if Sample can draw windows of `length` in `mode`.
  bool CanSample(ReplayMode mode, int length) const;

  // Fills `out` with `batch` windows of `length`. A truncated transition
  // bootstraps only if `bootstrap_truncated`.
  void Sample(ReplayMode mode, int batch, int length, bool bootstrap_truncated,
              Rng& rng, SequenceBatch& out) const;

  // A trial's saved state (navlab/state.h): every stored transition and the
  // episode bookkeeping, in entries named `prefix` + a name of its own.
  // A next observation that is the following transition's observation (every
  // step but an episode's last) is stored once. Load restores a buffer of
  // the same capacity and observation size exactly, and refuses any other
  // (Error naming the state).
  void Save(StateWriter& out, std::string_view prefix) const;
  void Load(const StateReader& in, std::string_view prefix);

 private:
  struct Episode {
    int64_t first;  // logical index of its first stored transition
    int64_t length;
  };

  // Copies logical transition `index` into row `row` of `out`.
  void CopyRow(int64_t index, int row, bool bootstrap_truncated,
               SequenceBatch& out) const;
  int64_t Slot(int64_t logical) const { return logical % capacity_; }

  int capacity_;
  int obs_dim_;
  int size_ = 0;
  int64_t total_ = 0;  // transitions ever added; logical index of the next
  std::vector<float> obs_, next_obs_, reward_;
  std::vector<int> action_;
  std::vector<uint8_t> terminated_, truncated_, starts_context_;
  std::deque<Episode> episodes_;
  bool episode_open_ = false;
};

}  // namespace navlab::rl

#endif  // NAVLAB_RL_REPLAY_H_
