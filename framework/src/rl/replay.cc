#include "navlab/rl/replay.h"

#include <algorithm>
#include <cstring>
#include <string>

#include <fmt/format.h>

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

// Slots [0, size_) hold the stored transitions, whether or not the ring has
// wrapped: the logical indices [total_ - size_, total_) map onto them.
void ReplayBuffer::Save(StateWriter& out, std::string_view prefix) const {
  const auto name = [&](std::string_view n) { return std::string(prefix).append(n); };
  const size_t n = static_cast<size_t>(size_);
  const size_t d = static_cast<size_t>(obs_dim_);
  out.Put(name("capacity"), capacity_);
  out.Put(name("obs_dim"), obs_dim_);
  out.Put(name("total"), total_);
  out.Put(name("episode_open"), episode_open_);
  out.PutArray(name("obs"), obs_.data(), n * d);
  out.PutArray(name("reward"), reward_.data(), n);
  out.PutArray(name("action"), action_.data(), n);
  out.PutArray(name("terminated"), terminated_.data(), n);
  out.PutArray(name("truncated"), truncated_.data(), n);
  out.PutArray(name("starts_context"), starts_context_.data(), n);
  // per slot, 1: its next observation is the next transition's observation
  // (bit for bit); the others' next observations in logical order
  std::vector<uint8_t> follows(n, 0);
  std::vector<float> rows;
  for (int64_t j = total_ - size_; j < total_; ++j) {
    const size_t slot = static_cast<size_t>(Slot(j));
    const float* next = &next_obs_[slot * d];
    if (j + 1 < total_ &&
        std::memcmp(next, &obs_[static_cast<size_t>(Slot(j + 1)) * d], d * sizeof(float)) == 0) {
      follows[slot] = 1;
    } else {
      rows.insert(rows.end(), next, next + d);
    }
  }
  out.PutVector(name("next_obs.follows"), follows);
  out.PutVector(name("next_obs.rows"), rows);
  out.PutVector(name("episodes"), std::vector<Episode>(episodes_.begin(), episodes_.end()));
}

void ReplayBuffer::Load(const StateReader& in, std::string_view prefix) {
  const auto name = [&](std::string_view n) { return std::string(prefix).append(n); };
  const auto corrupt = [&](std::string_view what) {
    return Error(fmt::format("{}: the replay buffer's state is inconsistent ({})\n  hint: "
                             "remove the state file to start the trial again",
                             in.source(), what));
  };
  const int capacity = in.Get<int>(name("capacity"));
  const int obs_dim = in.Get<int>(name("obs_dim"));
  if (capacity != capacity_ || obs_dim != obs_dim_) {
    throw Error(fmt::format(
        "{}: the replay buffer was saved with capacity {} and {} observation values; "
        "this one has {} and {} (the state comes from another experiment, or the "
        "encoders changed)\n  hint: resume with the experiment file that started the run",
        in.source(), capacity, obs_dim, capacity_, obs_dim_));
  }
  const int64_t total = in.Get<int64_t>(name("total"));
  if (total < 0) throw corrupt("a negative transition count");
  total_ = total;
  size_ = static_cast<int>(std::min<int64_t>(total_, capacity_));
  in.Get(name("episode_open"), episode_open_);
  const size_t n = static_cast<size_t>(size_);
  const size_t d = static_cast<size_t>(obs_dim_);
  in.GetArray(name("obs"), obs_.data(), n * d);
  in.GetArray(name("reward"), reward_.data(), n);
  in.GetArray(name("action"), action_.data(), n);
  in.GetArray(name("terminated"), terminated_.data(), n);
  in.GetArray(name("truncated"), truncated_.data(), n);
  in.GetArray(name("starts_context"), starts_context_.data(), n);
  std::vector<uint8_t> follows(n);
  in.GetArray(name("next_obs.follows"), follows.data(), n);
  std::vector<float> rows;
  in.GetVector(name("next_obs.rows"), rows);
  size_t row = 0;
  for (int64_t j = total_ - size_; j < total_; ++j) {
    const size_t slot = static_cast<size_t>(Slot(j));
    float* next = &next_obs_[slot * d];
    if (follows[slot] != 0) {
      if (j + 1 >= total_) throw corrupt("the newest transition has no successor");
      std::memcpy(next, &obs_[static_cast<size_t>(Slot(j + 1)) * d], d * sizeof(float));
    } else {
      if ((row + 1) * d > rows.size()) throw corrupt("too few next observations");
      std::memcpy(next, &rows[row * d], d * sizeof(float));
      ++row;
    }
  }
  if (row * d != rows.size()) throw corrupt("too many next observations");
  std::vector<Episode> episodes;
  in.GetVector(name("episodes"), episodes);
  // what Sample relies on: episodes in order, inside the stored range
  int64_t next_first = total_ - size_;
  for (const Episode& e : episodes) {
    if (e.first < next_first || e.length < 1 || e.first + e.length > total_) {
      throw corrupt("an episode outside the stored transitions");
    }
    next_first = e.first + e.length;
  }
  episodes_.assign(episodes.begin(), episodes.end());
}

}  // namespace navlab::rl
