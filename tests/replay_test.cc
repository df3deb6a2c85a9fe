// The replay memory (navlab/rl/replay.h): window layout in both sampling
// modes, uniform offsets, ring eviction, episode bookkeeping, padding and
// masks, bootstrap flags, determinism and errors; the saved state.
#include "navlab/rl/replay.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <map>
#include <set>
#include <string>
#include <utility>
#include <vector>

#include "navlab/error.h"
#include "navlab/state.h"

namespace navlab::rl {
namespace {

constexpr int kObsDim = 3;

// Transition number `id`: o = [id, id + 0.25, -id], o' = o + 0.5 in every
// element, a = id % 4, r = id / 10, so a sampled row tells which
// transition it is.
class Recorder {
 public:
  explicit Recorder(ReplayBuffer& buffer) : buffer_(buffer) {}

  void Add(int id, bool terminated = false, bool truncated = false) {
    obs_ = {static_cast<float>(id), static_cast<float>(id) + 0.25f,
            -static_cast<float>(id)};
    next_ = {obs_[0] + 0.5f, obs_[1] + 0.5f, obs_[2] + 0.5f};
    Transition t;
    t.observation = obs_;
    t.next_observation = next_;
    t.action = id % 4;
    t.reward = id / 10.0;
    t.terminated = terminated;
    t.truncated = truncated;
    buffer_.Add(t);
  }

  // Adds ids first..first+length-1 as one episode ending in `terminated`.
  void Episode(int first, int length) {
    for (int i = 0; i < length; ++i) Add(first + i, i == length - 1);
  }

 private:
  ReplayBuffer& buffer_;
  std::vector<float> obs_, next_;
};

// The transition id of row `row`, after checking that every field of the
// row belongs to that same transition.
int RowId(const SequenceBatch& b, int row) {
  const float id = b.obs(row, 0);
  EXPECT_EQ(b.obs(row, 1), id + 0.25f) << row;
  EXPECT_EQ(b.obs(row, 2), -id) << row;
  for (int j = 0; j < kObsDim; ++j)
    EXPECT_EQ(b.next_obs(row, j), b.obs(row, j) + 0.5f) << row;
  const int i = static_cast<int>(id);
  EXPECT_EQ(static_cast<float>(i), id) << row;
  EXPECT_EQ(b.action[static_cast<size_t>(row)], i % 4) << row;
  EXPECT_EQ(b.reward[static_cast<size_t>(row)], static_cast<float>(i / 10.0))
      << row;
  EXPECT_EQ(b.mask[static_cast<size_t>(row)], 1.0f) << row;
  return i;
}

TEST(ReplayTest, FlatWindowsAreConsecutiveInInsertionOrderAndCrossEpisodeEnds) {
  ReplayBuffer buffer(100, kObsDim);
  Recorder r(buffer);
  for (int e = 0; e < 5; ++e)
    r.Episode(7 * e, 7);  // ids 0..34, ends at 6, 13, ...
  r.Add(35);
  r.Add(36);
  EXPECT_EQ(buffer.size(), 37);
  EXPECT_EQ(buffer.num_episodes(), 6);
  Rng rng(1);
  SequenceBatch batch;
  const int B = 200, L = 10;
  buffer.Sample(ReplayMode::kFlat, B, L, true, rng, batch);
  ASSERT_EQ(batch.batch, B);
  ASSERT_EQ(batch.length, L);
  ASSERT_EQ(batch.obs.rows(), B * L);
  ASSERT_EQ(batch.obs.cols(), kObsDim);
  ASSERT_EQ(batch.mask.size(), static_cast<size_t>(B * L));
  int crossing = 0;
  for (int b = 0; b < B; ++b) {
    const int first = RowId(batch, b * L);
    EXPECT_GE(first, 0);
    EXPECT_LE(first, 37 - L);
    bool crosses = false;
    for (int t = 0; t < L; ++t) {
      const int id = RowId(batch, b * L + t);
      EXPECT_EQ(id, first + t) << "window " << b;
      const bool episode_end = id % 7 == 6 && id < 35;
      // only the terminal step of each episode has no bootstrap
      EXPECT_EQ(batch.bootstrap[static_cast<size_t>(b * L + t)],
                episode_end ? 0.0f : 1.0f)
          << id;
      crosses |= episode_end && t < L - 1;
    }
    crossing += crosses ? 1 : 0;
  }
  EXPECT_GT(crossing, 0);  // windows of 10 over episodes of 7 always cross
  EXPECT_EQ(crossing, B);
}

// Pearson's statistic of counts against a uniform expectation.
double ChiSquare(const std::vector<int>& counts) {
  double total = 0.0;
  for (int c : counts) total += c;
  const double expected = total / static_cast<double>(counts.size());
  double chi2 = 0.0;
  for (int c : counts) chi2 += (c - expected) * (c - expected) / expected;
  return chi2;
}

TEST(ReplayTest, FlatOffsetsCoverEveryStartUniformly) {
  // before and after the ring has wrapped: offsets 0..size-L over the stored
  // transitions, each equally likely
  for (int added : {20, 47}) {
    ReplayBuffer buffer(20, kObsDim);
    Recorder r(buffer);
    for (int i = 0; i < added; ++i) r.Add(i, i % 9 == 8);
    const int oldest = added - 20, L = 5;
    std::vector<int> counts(20 - L + 1, 0);
    Rng rng(2);
    SequenceBatch batch;
    for (int k = 0; k < 40; ++k) {
      buffer.Sample(ReplayMode::kFlat, 400, L, true, rng, batch);
      for (int b = 0; b < 400; ++b) {
        const int offset = static_cast<int>(batch.obs(b * L, 0)) - oldest;
        ASSERT_GE(offset, 0);
        ASSERT_LT(offset, static_cast<int>(counts.size()));
        ++counts[static_cast<size_t>(offset)];
      }
    }
    for (size_t i = 0; i < counts.size(); ++i) EXPECT_GT(counts[i], 0) << i;
    // 15 degrees of freedom: P(chi2 > 45) < 1e-4
    EXPECT_LT(ChiSquare(counts), 45.0) << added;
  }
}

TEST(ReplayTest, RingEvictionKeepsTheNewestTransitions) {
  ReplayBuffer buffer(10, kObsDim);
  Recorder r(buffer);
  for (int e = 0; e < 6; ++e) r.Episode(4 * e, 4);  // ids 0..23
  r.Add(24);                                        // an open episode
  EXPECT_EQ(buffer.size(), 10);
  EXPECT_EQ(buffer.capacity(), 10);
  // kept: 15 (the end of episode 12..15), 16..19, 20..23, 24
  EXPECT_EQ(buffer.num_episodes(), 4);
  Rng rng(3);
  SequenceBatch batch;
  // the only full-size window, across the ring's physical wrap
  buffer.Sample(ReplayMode::kFlat, 3, 10, true, rng, batch);
  for (int b = 0; b < 3; ++b) {
    for (int t = 0; t < 10; ++t) EXPECT_EQ(RowId(batch, b * 10 + t), 15 + t);
  }
  // episodic windows only see kept transitions, and the cut episode is 1 long
  std::map<int, int> starts;
  for (int k = 0; k < 50; ++k) {
    buffer.Sample(ReplayMode::kEpisodic, 8, 4, true, rng, batch);
    for (int b = 0; b < 8; ++b) {
      const int first = RowId(batch, b * 4);
      EXPECT_GE(first, 15);
      ++starts[first];
      if (first == 15) {
        for (int t = 1; t < 4; ++t)
          EXPECT_EQ(batch.mask[static_cast<size_t>(b * 4 + t)], 0.0f);
      }
    }
  }
  EXPECT_EQ(starts.size(), 4u);  // 15, 16, 20, 24: one window per episode
  for (int first : {15, 16, 20, 24}) EXPECT_GT(starts[first], 0) << first;
  // more evictions drop the episodes that have left completely
  for (int i = 25; i < 34; ++i) r.Add(i);
  EXPECT_EQ(buffer.num_episodes(), 1);  // 24..33, still open
  buffer.Sample(ReplayMode::kEpisodic, 2, 10, true, rng, batch);
  for (int t = 0; t < 10; ++t) EXPECT_EQ(RowId(batch, t), 24 + t);
}

TEST(ReplayTest, CapacityOneKeepsOnlyTheLastTransition) {
  ReplayBuffer buffer(1, kObsDim);
  Recorder r(buffer);
  r.Add(0);
  r.Add(1, true);
  r.Add(2);
  EXPECT_EQ(buffer.size(), 1);
  EXPECT_EQ(buffer.num_episodes(), 1);
  Rng rng(12);
  SequenceBatch batch;
  for (ReplayMode mode : {ReplayMode::kFlat, ReplayMode::kEpisodic}) {
    buffer.Sample(mode, 2, 1, true, rng, batch);
    EXPECT_EQ(RowId(batch, 0), 2);
    EXPECT_EQ(RowId(batch, 1), 2);
  }
}

TEST(ReplayTest, EpisodicWindowsStayInsideOneEpisode) {
  ReplayBuffer buffer(1000, kObsDim);
  Recorder r(buffer);
  const std::vector<int> lengths = {3, 12, 7, 1, 20, 6};
  std::vector<int> firsts;
  int id = 0;
  for (int len : lengths) {
    firsts.push_back(id);
    r.Episode(id, len);
    id += len;
  }
  EXPECT_EQ(buffer.num_episodes(), 6);
  auto episode_of = [&](int x) {
    for (size_t e = lengths.size(); e-- > 0;) {
      if (x >= firsts[e]) return static_cast<int>(e);
    }
    return -1;
  };
  const int L = 6;
  std::vector<int> episode_counts(lengths.size(), 0);
  std::map<int, std::set<int>> starts;  // episode -> window starts seen
  Rng rng(4);
  SequenceBatch batch;
  for (int k = 0; k < 100; ++k) {
    buffer.Sample(ReplayMode::kEpisodic, 60, L, true, rng, batch);
    for (int b = 0; b < 60; ++b) {
      const int first = RowId(batch, b * L);
      const int e = episode_of(first);
      const int len = lengths[static_cast<size_t>(e)];
      ++episode_counts[static_cast<size_t>(e)];
      starts[e].insert(first - firsts[static_cast<size_t>(e)]);
      const int real = std::min(len, L);
      for (int t = 0; t < L; ++t) {
        const size_t row = static_cast<size_t>(b * L + t);
        if (t < real) {
          const int x = RowId(batch, b * L + t);
          EXPECT_EQ(x, first + t);
          EXPECT_EQ(episode_of(x), e);
          const bool last = x == firsts[static_cast<size_t>(e)] + len - 1;
          EXPECT_EQ(batch.bootstrap[row], last ? 0.0f : 1.0f);
        } else {
          EXPECT_EQ(batch.mask[row], 0.0f);
        }
      }
    }
  }
  // each episode equally likely; every start inside the longer ones
  EXPECT_LT(ChiSquare(episode_counts), 25.0);  // 5 dof: P(> 25) < 2e-4
  for (size_t e = 0; e < lengths.size(); ++e) {
    const int span = std::max(0, lengths[e] - L);
    EXPECT_EQ(static_cast<int>(starts[static_cast<int>(e)].size()), span + 1)
        << e;
    EXPECT_EQ(*starts[static_cast<int>(e)].rbegin(), span) << e;
  }
}

TEST(ReplayTest, ShortEpisodesArePaddedAtTheEndWithMaskAndBootstrapZero) {
  ReplayBuffer buffer(100, kObsDim);
  Recorder r(buffer);
  r.Add(1);
  r.Add(2, false, true);  // truncated: bootstraps
  Rng rng(5);
  SequenceBatch batch;
  // a reused batch of another shape is resized
  batch.Resize(7, 3, 1);
  batch.obs.setConstant(9.0f);
  batch.next_obs.setConstant(9.0f);
  buffer.Sample(ReplayMode::kEpisodic, 2, 5, true, rng, batch);
  ASSERT_EQ(batch.obs.rows(), 10);
  ASSERT_EQ(batch.obs.cols(), kObsDim);
  ASSERT_EQ(batch.action.size(), 10u);
  for (int b = 0; b < 2; ++b) {
    EXPECT_EQ(RowId(batch, b * 5), 1);
    EXPECT_EQ(RowId(batch, b * 5 + 1), 2);
    EXPECT_EQ(batch.bootstrap[static_cast<size_t>(b * 5)], 1.0f);
    EXPECT_EQ(batch.bootstrap[static_cast<size_t>(b * 5 + 1)], 1.0f);
    for (int t = 2; t < 5; ++t) {
      const int row = b * 5 + t;
      const size_t k = static_cast<size_t>(row);
      EXPECT_EQ(batch.mask[k], 0.0f);
      EXPECT_EQ(batch.bootstrap[k], 0.0f);
      EXPECT_EQ(batch.reward[k], 0.0f);
      EXPECT_EQ(batch.action[k], 0);
      EXPECT_TRUE(batch.obs.row(row).isZero(0.0f));
      EXPECT_TRUE(batch.next_obs.row(row).isZero(0.0f));
    }
  }
}

// terminated never bootstraps; truncated does only when asked to; a step the
// runner stopped (EndEpisode) is neither and bootstraps.
TEST(ReplayTest, BootstrapFollowsTerminatedAndTruncated) {
  ReplayBuffer buffer(100, kObsDim);
  Recorder r(buffer);
  r.Add(0);
  r.Add(1, true, false);
  r.Add(2);
  r.Add(3, false, true);
  r.Add(4);
  buffer.EndEpisode();
  r.Add(5, true, true);  // both flags: terminated wins
  EXPECT_EQ(buffer.num_episodes(), 4);
  for (bool bootstrap_truncated : {true, false}) {
    const std::vector<float> expected = {
        1, 0, 1, bootstrap_truncated ? 1.0f : 0.0f, 1, 0};
    Rng rng(6);
    SequenceBatch batch;
    buffer.Sample(ReplayMode::kFlat, 1, 6, bootstrap_truncated, rng, batch);
    EXPECT_EQ(batch.bootstrap, expected);
    // the same flags in episodic windows
    for (int k = 0; k < 20; ++k) {
      buffer.Sample(ReplayMode::kEpisodic, 4, 2, bootstrap_truncated, rng,
                    batch);
      for (int row = 0; row < 8; ++row) {
        const size_t i = static_cast<size_t>(row);
        if (batch.mask[i] == 0.0f) continue;
        EXPECT_EQ(batch.bootstrap[i],
                  expected[static_cast<size_t>(RowId(batch, row))]);
      }
    }
  }
}

TEST(ReplayTest, EpisodesAreClosedByFlagsAndEndEpisodeOnly) {
  ReplayBuffer buffer(100, kObsDim);
  Recorder r(buffer);
  buffer.EndEpisode();  // nothing open: no empty episode
  EXPECT_EQ(buffer.num_episodes(), 0);
  r.Add(0);
  r.Add(1);
  EXPECT_EQ(buffer.num_episodes(), 1);
  buffer.EndEpisode();
  buffer.EndEpisode();
  EXPECT_EQ(buffer.num_episodes(), 1);
  r.Add(2, false, true);
  EXPECT_EQ(buffer.num_episodes(), 2);
  r.Add(3);
  EXPECT_EQ(buffer.num_episodes(), 3);
  // episodic windows of 3: {0, 1}, {2}, {3}, each padded
  Rng rng(7);
  SequenceBatch batch;
  std::set<int> firsts;
  for (int k = 0; k < 30; ++k) {
    buffer.Sample(ReplayMode::kEpisodic, 1, 3, true, rng, batch);
    const int first = RowId(batch, 0);
    firsts.insert(first);
    const int real = first == 0 ? 2 : 1;
    for (int t = 0; t < 3; ++t) {
      EXPECT_EQ(batch.mask[static_cast<size_t>(t)], t < real ? 1.0f : 0.0f)
          << first;
    }
  }
  EXPECT_EQ(firsts, (std::set<int>{0, 2, 3}));
}

TEST(ReplayTest, SamplingIsDeterministicForASeed) {
  auto fill = [](ReplayBuffer& buffer) {
    Recorder r(buffer);
    for (int e = 0; e < 12; ++e) r.Episode(10 * e, 3 + e % 5);
  };
  ReplayBuffer a(40, kObsDim), b(40, kObsDim);
  fill(a);
  fill(b);
  for (ReplayMode mode : {ReplayMode::kFlat, ReplayMode::kEpisodic}) {
    Rng ra(8), rb(8), rc(9);
    SequenceBatch x, y, z;
    a.Sample(mode, 16, 4, false, ra, x);
    b.Sample(mode, 16, 4, false, rb, y);
    a.Sample(mode, 16, 4, false, rc, z);
    EXPECT_EQ(x.obs, y.obs);
    EXPECT_EQ(x.next_obs, y.next_obs);
    EXPECT_EQ(x.action, y.action);
    EXPECT_EQ(x.reward, y.reward);
    EXPECT_EQ(x.bootstrap, y.bootstrap);
    EXPECT_EQ(x.mask, y.mask);
    EXPECT_NE(x.obs, z.obs);  // another seed: other windows
    // and the generators advanced alike
    EXPECT_EQ(ra.Next(), rb.Next());
  }
}

TEST(ReplayTest, CanSampleRules) {
  ReplayBuffer buffer(8, kObsDim);
  Recorder r(buffer);
  for (ReplayMode mode : {ReplayMode::kFlat, ReplayMode::kEpisodic}) {
    EXPECT_FALSE(buffer.CanSample(mode, 1));  // empty
  }
  r.Add(0);
  r.Add(1);
  r.Add(2);
  EXPECT_FALSE(buffer.CanSample(ReplayMode::kFlat, 0));
  EXPECT_FALSE(buffer.CanSample(ReplayMode::kEpisodic, 0));
  EXPECT_FALSE(buffer.CanSample(ReplayMode::kFlat, -1));
  EXPECT_TRUE(buffer.CanSample(ReplayMode::kFlat, 3));  // size >= L
  EXPECT_FALSE(buffer.CanSample(ReplayMode::kFlat, 4));
  EXPECT_TRUE(buffer.CanSample(ReplayMode::kEpisodic, 50));  // padded
  Rng rng(10);
  SequenceBatch batch;
  EXPECT_THROW(buffer.Sample(ReplayMode::kFlat, 2, 4, true, rng, batch), Error);
  EXPECT_THROW(buffer.Sample(ReplayMode::kEpisodic, 2, 0, true, rng, batch),
               Error);
  EXPECT_NO_THROW(buffer.Sample(ReplayMode::kFlat, 2, 3, true, rng, batch));
  for (int i = 3; i < 30; ++i) r.Add(i);
  EXPECT_TRUE(buffer.CanSample(ReplayMode::kFlat, 8));
  EXPECT_FALSE(
      buffer.CanSample(ReplayMode::kFlat, 9));  // longer than the capacity
}

TEST(ReplayTest, WrongSizesAreErrors) {
  EXPECT_THROW(ReplayBuffer(0, 3), Error);
  EXPECT_THROW(ReplayBuffer(10, 0), Error);
  ReplayBuffer buffer(10, kObsDim);
  Recorder(buffer).Add(0);
  const std::vector<float> right(kObsDim, 1.0f), short_obs(kObsDim - 1, 1.0f),
      long_obs(kObsDim + 1, 1.0f);
  for (const auto& [obs, next] :
       std::vector<std::pair<std::vector<float>, std::vector<float>>>{
           {short_obs, right},
           {long_obs, right},
           {right, short_obs},
           {right, long_obs}}) {
    Transition t;
    t.observation = obs;
    t.next_observation = next;
    try {
      buffer.Add(t);
      ADD_FAILURE() << "expected an error";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("observation size"),
                std::string::npos)
          << e.what();
    }
  }
  // a refused transition leaves the buffer unchanged
  EXPECT_EQ(buffer.size(), 1);
  EXPECT_EQ(buffer.num_episodes(), 1);
  Rng rng(11);
  SequenceBatch batch;
  buffer.Sample(ReplayMode::kFlat, 1, 1, true, rng, batch);
  EXPECT_EQ(RowId(batch, 0), 0);
}

// Add's starts_context flag comes back with every window whose first row is
// that transition, in both modes and after the ring wrapped.
TEST(ReplayTest, WindowsTellWhetherTheirFirstStepStartedAContext) {
  for (const ReplayMode mode : {ReplayMode::kFlat, ReplayMode::kEpisodic}) {
    ReplayBuffer buffer(40, kObsDim);
    std::vector<float> o(kObsDim);
    for (int id = 0; id < 100; ++id) {
      o = {static_cast<float>(id), static_cast<float>(id) + 0.25f, -static_cast<float>(id)};
      std::vector<float> next = {o[0] + 0.5f, o[1] + 0.5f, o[2] + 0.5f};
      Transition t;
      t.observation = o;
      t.next_observation = next;
      t.action = id % 4;
      t.reward = id / 10.0;
      t.terminated = id % 9 == 8;
      buffer.Add(t, /*starts_context=*/id % 9 == 0);
    }
    Rng rng(4);
    SequenceBatch batch;
    int flagged = 0;
    for (int k = 0; k < 20; ++k) {
      buffer.Sample(mode, 16, 4, true, rng, batch);
      for (int b = 0; b < 16; ++b) {
        const int first = RowId(batch, b * 4);
        EXPECT_EQ(batch.starts_context[static_cast<size_t>(b)] != 0, first % 9 == 0) << first;
        flagged += batch.starts_context[static_cast<size_t>(b)];
      }
    }
    EXPECT_GT(flagged, 0);
  }
}

// A stream of transitions as the runner hands them over: o_{t+1} of one step
// is o_t of the next, episodes of 5 to 11 steps end terminated, truncated or
// stopped by EndEpisode, and some steps start an acting context.
class Stream {
 public:
  explicit Stream(uint64_t seed) : rng_(seed) { Draw(obs_); }

  void Add(ReplayBuffer& buffer, int steps) {
    for (int i = 0; i < steps; ++i) {
      Draw(next_);
      Transition t;
      t.observation = obs_;
      t.next_observation = next_;
      t.action = static_cast<int>(rng_.UniformInt(4));
      t.reward = rng_.Uniform() - 0.5;
      const bool end = ++t_ == length_;
      const uint64_t how = rng_.UniformInt(3);
      t.terminated = end && how == 0;
      t.truncated = end && how == 1;
      buffer.Add(t, t_ == 1);
      obs_ = next_;
      if (end) {
        if (how == 2) buffer.EndEpisode();
        Draw(obs_);  // the next episode starts elsewhere
        t_ = 0;
        length_ = 5 + static_cast<int>(rng_.UniformInt(7));
      }
    }
  }

 private:
  void Draw(std::vector<float>& o) {
    o.resize(kObsDim);
    for (float& x : o) x = rng_.UniformFloat();
  }
  Rng rng_;
  std::vector<float> obs_, next_;
  int t_ = 0;
  int length_ = 7;
};

StateReader ReaderOf(const StateWriter& w) { return StateReader("test state", w.entries()); }

void ExpectSameBatches(const ReplayBuffer& a, const ReplayBuffer& b) {
  for (const ReplayMode mode : {ReplayMode::kFlat, ReplayMode::kEpisodic}) {
    Rng ra(3), rb(3);
    SequenceBatch x, y;
    for (int k = 0; k < 5; ++k) {
      a.Sample(mode, 8, 6, k % 2 == 0, ra, x);
      b.Sample(mode, 8, 6, k % 2 == 0, rb, y);
      EXPECT_EQ(x.obs, y.obs);
      EXPECT_EQ(x.next_obs, y.next_obs);
      EXPECT_EQ(x.action, y.action);
      EXPECT_EQ(x.reward, y.reward);
      EXPECT_EQ(x.bootstrap, y.bootstrap);
      EXPECT_EQ(x.mask, y.mask);
      EXPECT_EQ(x.starts_context, y.starts_context);
    }
  }
}

void ExpectSameState(const ReplayBuffer& a, const ReplayBuffer& b) {
  StateWriter wa, wb;
  a.Save(wa, "r.");
  b.Save(wb, "r.");
  ASSERT_EQ(wa.entries().size(), wb.entries().size());
  for (size_t i = 0; i < wa.entries().size(); ++i) {
    EXPECT_EQ(wa.entries()[i].name, wb.entries()[i].name);
    EXPECT_TRUE(wa.entries()[i].bytes == wb.entries()[i].bytes) << wa.entries()[i].name;
  }
}

// Saved part-filled, just full and wrapped, with an episode open or closed:
// the restored buffer samples and continues as the original does.
TEST(ReplayStateTest, LoadRestoresABufferThatContinuesIdentically) {
  for (const int steps : {0, 1, 37, 60, 61, 173}) {
    SCOPED_TRACE(steps);
    ReplayBuffer a(60, kObsDim), b(60, kObsDim);
    Stream stream(steps);
    stream.Add(a, steps);
    StateWriter saved;
    a.Save(saved, "replay.");
    b.Load(ReaderOf(saved), "replay.");
    EXPECT_EQ(b.size(), a.size());
    EXPECT_EQ(b.num_episodes(), a.num_episodes());
    ExpectSameState(a, b);
    if (a.size() >= 6) ExpectSameBatches(a, b);
    Stream more(99), same(99);
    more.Add(a, 45);
    same.Add(b, 45);
    ExpectSameBatches(a, b);
    ExpectSameState(a, b);
  }
}

// A next observation that is the following transition's observation is not
// stored again: the state holds one per episode end (and the newest).
TEST(ReplayStateTest, NextObservationsThatFollowAreStoredOnce) {
  ReplayBuffer buffer(50, kObsDim);
  Stream stream(5);
  stream.Add(buffer, 200);
  StateWriter w;
  buffer.Save(w, "");
  const StateReader r = ReaderOf(w);
  EXPECT_EQ(r.Bytes("obs").size(), 50u * kObsDim * sizeof(float));
  const size_t stored = r.Bytes("next_obs.rows").size() / (kObsDim * sizeof(float));
  EXPECT_GE(stored, 1u);
  EXPECT_LE(stored, 1u + 50u / 5u);
}

TEST(ReplayStateTest, AStateOfAnotherSizeIsRefused) {
  ReplayBuffer a(60, kObsDim);
  Stream(1).Add(a, 30);
  StateWriter w;
  a.Save(w, "replay.");
  for (auto [capacity, obs_dim] : {std::pair{61, kObsDim}, std::pair{60, kObsDim + 1}}) {
    ReplayBuffer b(capacity, obs_dim);
    try {
      b.Load(ReaderOf(w), "replay.");
      ADD_FAILURE() << "accepted";
    } catch (const Error& e) {
      const std::string what = e.what();
      EXPECT_NE(what.find("test state"), std::string::npos) << what;
      EXPECT_NE(what.find("capacity 60 and 3 observation values"), std::string::npos) << what;
    }
    EXPECT_EQ(b.size(), 0);
  }
}

}  // namespace
}  // namespace navlab::rl
