#include "navlab/rl/replay.h"

#include <algorithm>
#include <cstring>

#include "navlab/error.h"

namespace navlab::rl {

void SequenceBatch::Resize(int b, int l, int obs_dim) {
  batch = b;
  length = l;
  const size_t n = static_cast<size_t>(b) * static_cast<size_t>(l);
  obs.resize(static_cast<Eigen::Index>(n), obs_dim);
  next_obs.resize(static_cast<Eigen::Index>(n), obs_dim);
  action.resize(n);
  reward.resize(n);
  bootstrap.resize(n);
  mask.resize(n);
  starts_context.resize(static_cast<size_t>(b));
}

ReplayBuffer::ReplayBuffer(int capacity, int obs_dim)
    : capacity_(capacity), obs_dim_(obs_dim) {
  if (capacity < 1 || obs_dim < 1) {
    throw Error("replay buffer: capacity and observation size must be positive");
  }
  const size_t n = static_cast<size_t>(capacity);
  obs_.resize(n * static_cast<size_t>(obs_dim));
  next_obs_.resize(n * static_cast<size_t>(obs_dim));
  reward_.resize(n);
  action_.resize(n);
  terminated_.resize(n);
  truncated_.resize(n);
  starts_context_.resize(n);
}

void ReplayBuffer::Add(const Transition& t, bool starts_context) {
  if (static_cast<int>(t.observation.size()) != obs_dim_ ||
      static_cast<int>(t.next_observation.size()) != obs_dim_) {
    throw Error("replay buffer: observation size differs from the buffer's");
  }
  const int64_t slot = Slot(total_);
  const size_t off = static_cast<size_t>(slot) * static_cast<size_t>(obs_dim_);
  std::memcpy(&obs_[off], t.observation.data(), sizeof(float) * t.observation.size());
  std::memcpy(&next_obs_[off], t.next_observation.data(),
              sizeof(float) * t.next_observation.size());
  reward_[static_cast<size_t>(slot)] = static_cast<float>(t.reward);
  action_[static_cast<size_t>(slot)] = t.action;
  terminated_[static_cast<size_t>(slot)] = t.terminated ? 1 : 0;
  truncated_[static_cast<size_t>(slot)] = t.truncated ? 1 : 0;
  starts_context_[static_cast<size_t>(slot)] = starts_context ? 1 : 0;

  if (!episode_open_) {
    episodes_.push_back({total_, 0});
    episode_open_ = true;
  }
  ++episodes_.back().length;
  ++total_;
  size_ = static_cast<int>(std::min<int64_t>(total_, capacity_));
  // evict what the ring overwrote from the oldest episode
  const int64_t oldest = total_ - size_;
  while (!episodes_.empty() && episodes_.front().first < oldest) {
    Episode& e = episodes_.front();
    const int64_t lost = oldest - e.first;
    if (lost >= e.length) {
      episodes_.pop_front();
    } else {
      e.first += lost;
      e.length -= lost;
    }
  }
  if (t.terminated || t.truncated) episode_open_ = false;
}

void ReplayBuffer::EndEpisode() { episode_open_ = false; }

bool ReplayBuffer::CanSample(ReplayMode mode, int length) const {
  if (length < 1) return false;
  if (mode == ReplayMode::kFlat) return size_ >= length;
  return size_ > 0;
}

void ReplayBuffer::CopyRow(int64_t index, int row, bool bootstrap_truncated,
                           SequenceBatch& out) const {
  const size_t slot = static_cast<size_t>(Slot(index));
  const size_t off = slot * static_cast<size_t>(obs_dim_);
  std::memcpy(out.obs.row(row).data(), &obs_[off], sizeof(float) * static_cast<size_t>(obs_dim_));
  std::memcpy(out.next_obs.row(row).data(), &next_obs_[off],
              sizeof(float) * static_cast<size_t>(obs_dim_));
  const size_t r = static_cast<size_t>(row);
  out.action[r] = action_[slot];
  out.reward[r] = reward_[slot];
  const bool stop = terminated_[slot] != 0 || (truncated_[slot] != 0 && !bootstrap_truncated);
  out.bootstrap[r] = stop ? 0.0f : 1.0f;
  out.mask[r] = 1.0f;
}

void ReplayBuffer::Sample(ReplayMode mode, int batch, int length,
                          bool bootstrap_truncated, Rng& rng,
                          SequenceBatch& out) const {
  if (!CanSample(mode, length)) {
    throw Error("replay buffer: not enough transitions to sample windows of " +
                std::to_string(length));
  }
  out.Resize(batch, length, obs_dim_);
  const int64_t oldest = total_ - size_;
  for (int b = 0; b < batch; ++b) {
    const int base = b * length;
    if (mode == ReplayMode::kFlat) {
      const int64_t offset =
          static_cast<int64_t>(rng.UniformInt(static_cast<uint64_t>(size_ - length + 1)));
      for (int t = 0; t < length; ++t) {
        CopyRow(oldest + offset + t, base + t, bootstrap_truncated, out);
      }
      out.starts_context[static_cast<size_t>(b)] = starts_context_[static_cast<size_t>(Slot(oldest + offset))];
      continue;
    }
    const Episode& e = episodes_[rng.UniformInt(episodes_.size())];
    const int64_t span = std::max<int64_t>(0, e.length - length);
    const int64_t start =
        e.first + static_cast<int64_t>(rng.UniformInt(static_cast<uint64_t>(span + 1)));
    const int n = static_cast<int>(std::min<int64_t>(length, e.length));
    for (int t = 0; t < n; ++t) CopyRow(start + t, base + t, bootstrap_truncated, out);
    out.starts_context[static_cast<size_t>(b)] = starts_context_[static_cast<size_t>(Slot(start))];
    for (int t = n; t < length; ++t) {
      const int row = base + t;
      out.obs.row(row).setZero();
      out.next_obs.row(row).setZero();
      const size_t r = static_cast<size_t>(row);
      out.action[r] = 0;
      out.reward[r] = 0.0f;
      out.bootstrap[r] = 0.0f;
      out.mask[r] = 0.0f;
    }
  }
}

}  // namespace navlab::rl
