// The water-maze measures on paths whose answers are known by construction,
// and the stuck rule on random-action paths with the paper's kinematics.
#include "navlab/measures.h"

#include <gtest/gtest.h>

#include <cmath>
#include <stdexcept>
#include <string>
#include <vector>

#include "navlab/maze.h"
#include "navlab/random.h"
#include "testing/allocation_counter.h"

namespace navlab::measures {
namespace {

using maze::kPi;

// A path under construction: poses appended one by one.
struct Track {
  std::vector<double> x, y, h;
  void Add(double px, double py, double ph) {
    x.push_back(px);
    y.push_back(py);
    h.push_back(ph);
  }
  // Moves `distance` along the current heading.
  void Forward(double distance = 1.0) {
    Add(x.back() + distance * std::cos(h.back()),
        y.back() + distance * std::sin(h.back()), h.back());
  }
  void Turn(double angle) {
    Add(x.back(), y.back(), maze::WrapAngle(h.back() + angle));
  }
  Path path() const { return {x, y, h}; }
  int steps() const { return static_cast<int>(x.size()) - 1; }
};

// The paper's pool: a circle of radius 10 at the origin, step length 1, the
// platform (and the reference) of radius 0.75 at (3.5, 0).
EpisodeContext Pool(double px = 3.5, double py = 0.0) {
  EpisodeContext c;
  c.arena.shape = ArenaGeometry::Shape::kCircle;
  c.arena.radius = 10.0;
  c.platform = {px, py, 0.75, true};
  c.reference = c.platform;
  c.step_length = 1.0;
  return c;
}

// A circle of `n` poses around (cx, cy), heading along the tangent.
Track Circle(double cx, double cy, double radius, int n, double turns = 1.0) {
  Track t;
  for (int k = 0; k < n; ++k) {
    const double a = 2 * kPi * turns * k / n;
    t.Add(cx + radius * std::cos(a), cy + radius * std::sin(a),
          maze::WrapAngle(a + kPi / 2));
  }
  return t;
}

// From (-9, 0) facing +x, 12 unit steps: the first pose inside the platform
// at (3.5, 0) is (3, 0), after 12 steps.
Track StraightSwim() {
  Track t;
  t.Add(-9.0, 0.0, 0.0);
  for (int k = 0; k < 12; ++k) t.Forward();
  return t;
}

TEST(Measures, StraightSwimToThePlatform) {
  EpisodeContext c = Pool();
  c.success = true;
  const EpisodeMeasures m = Measure(StraightSwim().path(), c);
  EXPECT_EQ(m.latency, 12);
  EXPECT_DOUBLE_EQ(m.path_length, 12.0);
  // distances 12.5, 11.5, ..., 0.5: their mean is 6.5
  EXPECT_DOUBLE_EQ(m.mean_distance_to_platform, 6.5);
  EXPECT_NEAR(m.cumulative_search_error, 0.0, 1e-9);
  EXPECT_DOUBLE_EQ(m.corridor_share, 1.0);
  EXPECT_DOUBLE_EQ(m.initial_heading_error, 0.0);
  // x = 1, 2, 3 lie in the target quadrant, x = -9..-1 in the opposite one,
  // x = 0 (the centre) in none
  EXPECT_DOUBLE_EQ(m.target_quadrant_share, 3.0 / 13);
  EXPECT_DOUBLE_EQ(m.opposite_quadrant_share, 9.0 / 13);
  EXPECT_EQ(m.platform_crossings, 1);  // the final pose
  EXPECT_EQ(m.annulus_crossings, 2);   // |x| in (2.75, 4.25): x = -4 and 3
  EXPECT_DOUBLE_EQ(m.wall_zone_share, 2.0 / 13);  // x = -9, -8
  EXPECT_EQ(m.stuck, Stuck::kNo);
  EXPECT_EQ(m.strategy, Strategy::kDirect);
}

TEST(Measures, SearchErrorCountsTheWaitAtTheStart) {
  // turning in place for 6 steps before the straight swim adds 6 samples at
  // the start distance, 12.5 each, and nothing else
  Track t;
  t.Add(-9.0, 0.0, 0.0);
  for (int k = 0; k < 6; ++k) t.Turn(k % 2 == 0 ? 0.2 : -0.2);
  for (int k = 0; k < 12; ++k) t.Forward();
  EpisodeContext c = Pool();
  EXPECT_NEAR(Measure(t.path(), c).cumulative_search_error, 6 * 12.5, 1e-9);
  EXPECT_EQ(Measure(t.path(), c).latency, 18);
  // step_length 0: the largest displacement (1) is the ideal speed
  c.step_length = 0.0;
  EXPECT_NEAR(Measure(t.path(), c).cumulative_search_error, 6 * 12.5, 1e-9);
  // a slower ideal swim (0.5 per sample) has a larger sum: its 25 samples
  // 12.5, 12, ..., 0.5 sum to 162.5, the path's 19 to 7 * 12.5 + 72 = 159.5
  c.step_length = 0.5;
  EXPECT_NEAR(Measure(t.path(), c).cumulative_search_error, 159.5 - 162.5,
              1e-9);
}

TEST(Measures, SearchErrorIsNaNWithoutAnySpeed) {
  Track t;
  t.Add(-9.0, 0.0, 0.0);
  for (int k = 0; k < 10; ++k) t.Turn(0.2);
  EpisodeContext c = Pool();
  c.step_length = 0.0;
  const EpisodeMeasures m = Measure(t.path(), c);
  EXPECT_TRUE(std::isnan(m.cumulative_search_error));
  EXPECT_TRUE(std::isnan(m.initial_heading_error));  // never got 0.5 away
  EXPECT_DOUBLE_EQ(m.corridor_share, 0.0);           // never left the apex
  EXPECT_EQ(m.strategy, Strategy::kUnclassified);    // no swim
}

TEST(Measures, InitialHeadingError) {
  // from (-9, 0), turn left twice, then swim at heading 0.4: the first pose
  // 0.5 or more from the start is one step along heading 0.4
  Track t;
  t.Add(-9.0, 0.0, 0.0);
  t.Turn(0.2);
  t.Turn(0.2);
  t.Forward();
  t.Forward();
  EXPECT_NEAR(Measure(t.path(), Pool()).initial_heading_error, 0.4, 1e-12);
  // swimming away: pi
  Track away;
  away.Add(-9.0, 0.0, kPi);
  away.Forward();
  EXPECT_NEAR(Measure(away.path(), Pool()).initial_heading_error, kPi, 1e-12);
}

TEST(Measures, InsideMeansStrictlyInside) {
  // the platform at (3.75, 0): x = 3 is on its edge, x = 3.5 inside
  Track t;
  t.Add(2.0, 0.0, 0.0);
  t.Forward();
  t.Forward(0.5);
  const EpisodeMeasures m = Measure(t.path(), Pool(3.75, 0.0));
  EXPECT_EQ(m.latency, 2);
  EXPECT_EQ(m.platform_crossings, 1);
  // starting inside is no entry; leaving and coming back is one
  Track back;
  back.Add(3.5, 0.0, kPi);
  back.Forward();
  back.Forward();
  back.Turn(kPi);
  back.Forward();
  back.Forward();
  EpisodeContext c = Pool(3.5, 0.0);
  c.platform.present = false;
  const EpisodeMeasures b = Measure(back.path(), c);
  EXPECT_EQ(b.platform_crossings, 1);
  EXPECT_EQ(b.latency, back.steps());
}

TEST(Measures, CircleAlongTheWall) {
  const Track t = Circle(0.0, 0.0, 9.0, 200);
  const EpisodeMeasures m = Measure(t.path(), Pool());
  EXPECT_DOUBLE_EQ(m.wall_zone_share, 1.0);
  EXPECT_NEAR(m.target_quadrant_share, 0.25, 0.01);
  EXPECT_NEAR(m.opposite_quadrant_share, 0.25, 0.01);
  EXPECT_EQ(m.platform_crossings, 0);
  EXPECT_EQ(m.annulus_crossings, 0);
  EXPECT_EQ(m.latency, 199);  // never on the platform: all steps
  EXPECT_EQ(m.stuck, Stuck::kNo);
  EXPECT_EQ(m.strategy, Strategy::kThigmotaxis);
}

TEST(Measures, SpiralOutFromTheCentre) {
  // r from 0.5 to 9.5 over three turns; it passes the platform centre (3.5,
  // 0) once, at the end of the first turn
  Track t;
  const int n = 601;
  for (int k = 0; k < n; ++k) {
    const double s = static_cast<double>(k) / (n - 1);
    const double a = 6 * kPi * s;
    const double r = 0.5 + 9.0 * s;
    t.Add(r * std::cos(a), r * std::sin(a), maze::WrapAngle(a + kPi / 2));
  }
  const EpisodeMeasures m = Measure(t.path(), Pool());
  EXPECT_NEAR(m.wall_zone_share, 1.5 / 9.0, 0.005);  // r >= 8
  EXPECT_EQ(m.platform_crossings, 1);
  EXPECT_EQ(m.annulus_crossings, 1);  // r rises through (2.75, 4.25) once
  EXPECT_EQ(m.strategy, Strategy::kRandom);
}

TEST(Measures, PathInOneQuadrant) {
  // a zigzag between x = 5 and x = 8, |y| <= 1: all within 45 degrees of +x
  Track t;
  for (int k = 0; k < 40; ++k) {
    t.Add(5.0 + 3.0 * (k % 4) / 3.0, k % 2 == 0 ? 1.0 : -1.0, 0.0);
  }
  const EpisodeMeasures m = Measure(t.path(), Pool());
  EXPECT_DOUBLE_EQ(m.target_quadrant_share, 1.0);
  EXPECT_DOUBLE_EQ(m.opposite_quadrant_share, 0.0);
  // the same path with the reference on the other side
  EpisodeContext c = Pool();
  c.reference = {-3.5, 0.0, 0.75, true};
  const EpisodeMeasures other = Measure(t.path(), c);
  EXPECT_DOUBLE_EQ(other.target_quadrant_share, 0.0);
  EXPECT_DOUBLE_EQ(other.opposite_quadrant_share, 1.0);
}

TEST(Measures, ProbeCrossingsThroughThePlatformSite) {
  // platform absent: x = 0 -> 7 -> 0 -> 7 along y = 0 in steps of 0.5
  // crosses the site (3.5, 0) three times
  Track t;
  t.Add(0.0, 0.0, 0.0);
  for (int pass = 0; pass < 3; ++pass) {
    for (int k = 0; k < 14; ++k) {
      t.Add(t.x.back() + (pass % 2 == 0 ? 0.5 : -0.5), 0.0,
            pass % 2 == 0 ? 0.0 : kPi);
    }
  }
  EpisodeContext c = Pool();
  c.platform.present = false;
  c.reference.present = false;
  const EpisodeMeasures m = Measure(t.path(), c);
  EXPECT_EQ(m.platform_crossings, 3);
  EXPECT_EQ(m.annulus_crossings, 3);
  EXPECT_EQ(m.latency, t.steps());  // absent: all steps
  EXPECT_EQ(m.stuck, Stuck::kNo);
}

TEST(Measures, ProbeFocalSearchAtTheSite) {
  // loops of radius 1.2 around the empty site
  const Track t = Circle(5.0, 0.0, 1.2, 120, 3.0);
  EpisodeContext c = Pool(5.0, 0.0);
  c.platform.present = false;
  const EpisodeMeasures m = Measure(t.path(), c);
  EXPECT_EQ(m.latency, t.steps());
  EXPECT_DOUBLE_EQ(m.target_quadrant_share, 1.0);
  EXPECT_EQ(m.platform_crossings, 0);
  EXPECT_NEAR(m.mean_distance_to_platform, 1.2, 1e-12);
  EXPECT_EQ(m.strategy, Strategy::kFocal);
}

TEST(Measures, ReversalWithFocusAtTheOldSite) {
  // the platform moved to (-5, 0); the agent loops around the old (5, 0)
  const Track t = Circle(5.0, 0.0, 1.2, 120, 3.0);
  EpisodeContext c = Pool(-5.0, 0.0);
  c.reference = {5.0, 0.0, 0.75, true};
  const EpisodeMeasures m = Measure(t.path(), c);
  EXPECT_DOUBLE_EQ(m.target_quadrant_share, 1.0);  // around the reference
  EXPECT_EQ(m.strategy, Strategy::kPerseverance);
  // without the reversal the same loops are a focal search
  EXPECT_EQ(Measure(t.path(), Pool(5.0, 0.0)).strategy, Strategy::kFocal);
}

TEST(Measures, ChainingAtThePlatformsDistance) {
  // a probe: circling at the site's distance from the centre
  const Track t = Circle(0.0, 0.0, 3.5, 200, 2.0);
  EpisodeContext c = Pool(0.0, 3.5);
  c.platform.present = false;
  const EpisodeMeasures m = Measure(t.path(), c);
  EXPECT_EQ(m.strategy, Strategy::kChaining);
  EXPECT_EQ(m.annulus_crossings, 0);  // it starts inside and never leaves
}

TEST(Measures, ScanningTheCentre) {
  // sweeps of x in [-4, 4] at y = -3, -2, ..., 3
  Track t;
  for (int row = 0; row < 7; ++row) {
    for (int k = 0; k <= 8; ++k) {
      const double x = row % 2 == 0 ? -4.0 + k : 4.0 - k;
      t.Add(x, -3.0 + row, row % 2 == 0 ? 0.0 : kPi);
    }
  }
  const EpisodeMeasures m = Measure(t.path(), Pool(6.0, 4.0));
  EXPECT_DOUBLE_EQ(m.wall_zone_share, 0.0);
  EXPECT_EQ(m.strategy, Strategy::kScanning);
}

TEST(Measures, DirectedSearchInsideTheCorridor) {
  // from (-5, 0) towards the platform at (4, 0), zigzagging inside the
  // +-20 degree corridor (lateral offset 0.9 of its half width)
  // `width`: the lateral offset in units of the corridor's half width
  const auto zigzag = [](double width) {
    Track t;
    for (int k = 0; k <= 17; ++k) {
      const double along = 0.5 * k;
      const double side = k % 2 == 0 ? -1.0 : 1.0;
      t.Add(-5.0 + along, side * width * along * std::tan(20 * kPi / 180), 0.0);
    }
    return t;
  };
  const Track t = zigzag(0.9);
  const EpisodeMeasures m = Measure(t.path(), Pool(4.0, 0.0));
  EXPECT_DOUBLE_EQ(m.corridor_share, 1.0);
  EXPECT_EQ(m.strategy, Strategy::kDirected);
  // the same zigzag outside the corridor (1.5 of its half width) is not
  const Track wide = zigzag(1.5);
  const EpisodeMeasures w = Measure(wide.path(), Pool(4.0, 0.0));
  EXPECT_DOUBLE_EQ(w.corridor_share, 0.0);
  EXPECT_NE(w.strategy, Strategy::kDirected);
}

TEST(Measures, SquareArenaUsesChebyshevDistance) {
  EpisodeContext c = Pool();
  c.arena.shape = ArenaGeometry::Shape::kSquare;
  // (8.5, 8.5): Chebyshev 0.85, in the wall zone (Euclidean 1.2);
  // (7, 7): Chebyshev 0.7, not (Euclidean 0.99); (0, 9): 0.9, in
  Track t;
  t.Add(8.5, 8.5, 0.0);
  t.Add(7.0, 7.0, 0.0);
  t.Add(0.0, 9.0, 0.0);
  t.Add(1.0, 1.0, 0.0);
  EXPECT_DOUBLE_EQ(Measure(t.path(), c).wall_zone_share, 0.5);
  // in the circle, (7, 7) is in the wall zone too
  c.arena.shape = ArenaGeometry::Shape::kCircle;
  EXPECT_DOUBLE_EQ(Measure(t.path(), c).wall_zone_share, 0.75);
}

TEST(Measures, SquareArenaThigmotaxis) {
  // once around the square at Chebyshev distance 9
  Track t;
  t.Add(9.0, -9.0, kPi / 2);
  for (int side = 0; side < 4; ++side) {
    for (int k = 0; k < 18; ++k) t.Forward();
    t.Turn(kPi / 2);
  }
  EpisodeContext c = Pool();
  c.arena.shape = ArenaGeometry::Shape::kSquare;
  const EpisodeMeasures m = Measure(t.path(), c);
  EXPECT_DOUBLE_EQ(m.wall_zone_share, 1.0);
  EXPECT_EQ(m.strategy, Strategy::kThigmotaxis);
}

TEST(Measures, UnknownShapeLeavesTheWallMeasuresOut) {
  EpisodeContext c = Pool();
  c.arena.shape = ArenaGeometry::Shape::kUnknown;
  const EpisodeMeasures wall = Measure(Circle(0, 0, 9.0, 200).path(), c);
  EXPECT_TRUE(std::isnan(wall.wall_zone_share));
  EXPECT_EQ(wall.strategy, Strategy::kUnclassified);
  EXPECT_NEAR(wall.target_quadrant_share, 0.25, 0.01);
  // the measures that need no wall are still there
  c.success = true;
  const EpisodeMeasures direct = Measure(StraightSwim().path(), c);
  EXPECT_EQ(direct.latency, 12);
  EXPECT_EQ(direct.strategy, Strategy::kDirect);
}

TEST(Measures, RejectsEmptyAndMismatchedSpans) {
  const std::vector<double> three = {0, 1, 2}, two = {0, 1}, none;
  EXPECT_THROW(Measure({none, none, none}, Pool()), std::invalid_argument);
  EXPECT_THROW(Measure({three, two, three}, Pool()), std::invalid_argument);
  EXPECT_THROW(Measure({three, three, two}, Pool()), std::invalid_argument);
  EXPECT_NO_THROW(Measure({three, three, three}, Pool()));
  // one pose: nothing moved
  const std::vector<double> one = {1.0};
  const EpisodeMeasures m = Measure({one, one, one}, Pool());
  EXPECT_EQ(m.latency, 0);
  EXPECT_DOUBLE_EQ(m.path_length, 0.0);
  EXPECT_TRUE(std::isnan(m.corridor_share));
}

TEST(Measures, ScriptedSwimmerWithThePapersKinematicsIsDirect) {
  // turn (0.2 rad) until facing the platform within 0.1 rad, then swim (1
  // unit); from four starts at the wall, facing the centre
  const EpisodeContext c = Pool(3.0, 2.0);
  for (double a : {0.0, kPi / 2, kPi, -kPi / 2}) {
    Track t;
    t.Add(9.9 * std::cos(a), 9.9 * std::sin(a), maze::WrapAngle(a + kPi));
    while (t.steps() < 500 &&
           std::hypot(t.x.back() - 3.0, t.y.back() - 2.0) >= 0.75) {
      const double error = maze::WrapAngle(
          std::atan2(2.0 - t.y.back(), 3.0 - t.x.back()) - t.h.back());
      if (std::abs(error) > 0.1) {
        t.Turn(error > 0 ? 0.2 : -0.2);
      } else {
        t.Forward();
      }
    }
    EpisodeContext done = c;
    done.success = true;
    const EpisodeMeasures m = Measure(t.path(), done);
    SCOPED_TRACE(a);
    EXPECT_EQ(m.latency, t.steps());
    EXPECT_EQ(m.strategy, Strategy::kDirect);
    EXPECT_LE(m.initial_heading_error, 0.1);
    EXPECT_GT(m.corridor_share, 0.5);
    EXPECT_EQ(m.stuck, Stuck::kNo);
  }
}

// --- stuck ---------------------------------------------------------------

// A random-action episode with the paper's kinematics: circular pool R = 10,
// actions stay / turn -0.2 / turn +0.2 / forward 1 (rejected if it would end
// at or beyond the wall), start at radius 9.9 facing the centre.
Track RandomEpisode(Rng& rng, int steps = 500) {
  const double a = rng.Uniform(-kPi, kPi);
  Track t;
  t.Add(9.9 * std::cos(a), 9.9 * std::sin(a), maze::WrapAngle(a + kPi));
  for (int s = 0; s < steps; ++s) {
    switch (rng.UniformInt(4)) {
      case 0:
        t.Turn(0.0);
        break;
      case 1:
        t.Turn(-0.2);
        break;
      case 2:
        t.Turn(0.2);
        break;
      default: {
        const double nx = t.x.back() + std::cos(t.h.back());
        const double ny = t.y.back() + std::sin(t.h.back());
        if (std::hypot(nx, ny) < 10.0) {
          t.Add(nx, ny, t.h.back());
        } else {
          t.Turn(0.0);
        }
      }
    }
  }
  return t;
}

TEST(Stuck, RandomAgentsAreNearlyNeverStuck) {
  Rng rng(DeriveSeed(2026, "measures_test.random"));
  const int episodes = 2000;
  int stuck = 0, pinned = 0, thigmotaxis = 0;
  for (int e = 0; e < episodes; ++e) {
    const Track t = RandomEpisode(rng);
    const EpisodeMeasures m = Measure(t.path(), Pool());
    if (m.stuck != Stuck::kNo) ++stuck;
    if (m.strategy == Strategy::kThigmotaxis) ++thigmotaxis;
    // the rule's first half alone (no move over the last 50 poses) is met
    // by many: the random agent often sits against the wall
    bool still = true;
    for (size_t k = t.x.size() - 50; k < t.x.size(); ++k) {
      still = still && std::hypot(t.x[k] - t.x.back(), t.y[k] - t.y.back()) <=
                           1.0 + 1e-6;
    }
    if (still) ++pinned;
  }
  EXPECT_LE(stuck, episodes / 200) << "pinned: " << pinned;
  EXPECT_GE(pinned, episodes / 20);  // the test does probe the hard case
  // and, spending its time at the wall, it swims in thigmotaxis
  EXPECT_GE(thigmotaxis, episodes * 9 / 10);
}

TEST(Stuck, TurningBackAndForthInPlace) {
  Rng rng(7);
  Track t = RandomEpisode(rng, 200);
  // move off the wall to a fixed interior pose, then rock left and right
  t.Add(2.0, 3.0, 1.0);
  for (int k = 0; k < 100; ++k) t.Turn(k % 2 == 0 ? 0.2 : -0.2);
  EXPECT_EQ(Measure(t.path(), Pool()).stuck, Stuck::kTurning);
  // with some noise: a wider swing and one stray forward step
  Track noisy = t;
  noisy.Turn(0.2);
  noisy.Turn(0.2);
  noisy.Forward();
  for (int k = 0; k < 20; ++k) noisy.Turn(k % 2 == 0 ? -0.2 : 0.2);
  EXPECT_EQ(Measure(noisy.path(), Pool()).stuck, Stuck::kTurning);
  // a successful episode is never stuck
  EpisodeContext c = Pool();
  c.success = true;
  EXPECT_EQ(Measure(t.path(), c).stuck, Stuck::kNo);
}

TEST(Stuck, SpinningInPlace) {
  Track t;
  t.Add(-2.0, 1.0, 0.0);
  for (int k = 0; k < 80; ++k) t.Turn(0.2);
  EXPECT_EQ(Measure(t.path(), Pool()).stuck, Stuck::kTurning);
}

TEST(Stuck, PressingAgainstTheWall) {
  // at radius 9.9 facing outward, every forward move rejected
  const double a = 2.0;
  Track t;
  t.Add(5 * std::cos(a), 5 * std::sin(a), a);
  t.Add(9.9 * std::cos(a), 9.9 * std::sin(a), a);
  for (int k = 0; k < 60; ++k) t.Turn(0.0);
  EXPECT_EQ(Measure(t.path(), Pool()).stuck, Stuck::kWall);
  // rocking +-0.2 rad around the outward heading is still pressing
  for (int k = 0; k < 60; ++k) t.Turn(k % 2 == 0 ? 0.2 : -0.2);
  EXPECT_EQ(Measure(t.path(), Pool()).stuck, Stuck::kWall);
  // facing along the wall, it is turning, not pressing
  Track along;
  along.Add(9.9 * std::cos(a), 9.9 * std::sin(a), a + kPi / 2);
  for (int k = 0; k < 60; ++k) along.Turn(k % 2 == 0 ? 0.2 : -0.2);
  EXPECT_EQ(Measure(along.path(), Pool()).stuck, Stuck::kTurning);
}

TEST(Stuck, PressingAgainstASquaresWall) {
  EpisodeContext c = Pool();
  c.arena.shape = ArenaGeometry::Shape::kSquare;
  Track t;
  t.Add(9.9, 3.0, 0.1);  // facing +x, into the wall x = 10
  for (int k = 0; k < 60; ++k) t.Turn(0.0);
  EXPECT_EQ(Measure(t.path(), c).stuck, Stuck::kWall);
  Track up;
  up.Add(9.9, 3.0, kPi);  // facing away from it
  for (int k = 0; k < 60; ++k) up.Turn(0.0);
  EXPECT_EQ(Measure(up.path(), c).stuck, Stuck::kTurning);
}

TEST(Stuck, NeedsAFullWindow) {
  Track t;
  t.Add(2.0, 3.0, 1.0);
  for (int k = 0; k < 48; ++k) t.Turn(k % 2 == 0 ? 0.2 : -0.2);  // 49 poses
  EXPECT_EQ(Measure(t.path(), Pool()).stuck, Stuck::kNo);
  t.Turn(0.2);  // 50 poses
  EXPECT_EQ(Measure(t.path(), Pool()).stuck, Stuck::kTurning);
}

// --- output and cost -------------------------------------------------------

TEST(Measures, CsvRow) {
  EpisodeMeasures m;
  m.latency = 17;
  m.mean_distance_to_platform = 0.1;
  m.cumulative_search_error = 1.0 / 3.0;
  m.target_quadrant_share = std::nan("");
  m.opposite_quadrant_share = 0.0;
  m.platform_crossings = 2;
  m.annulus_crossings = 5;
  m.wall_zone_share = 1.0;
  m.corridor_share = 0.25;
  m.initial_heading_error = kPi;
  m.stuck = Stuck::kWall;
  m.strategy = Strategy::kPerseverance;
  std::string row = "x";
  AppendMeasureCsv(m, row);
  EXPECT_EQ(row,
            "x,17,0.1,0.3333333333333333,NaN,0,2,5,1,0.25,3.141592653589793,"
            "wall,perseverance");
  // one value per column
  size_t commas = 0;
  for (char ch : row) commas += ch == ',';
  EXPECT_EQ(commas, MeasureColumns().size());
  EXPECT_EQ(MeasureColumns().front(), "latency");
  EXPECT_EQ(MeasureColumns().back(), "strategy");
}

TEST(Measures, Names) {
  EXPECT_STREQ(StrategyName(Strategy::kDirect), "direct");
  EXPECT_STREQ(StrategyName(Strategy::kThigmotaxis), "thigmotaxis");
  EXPECT_STREQ(StrategyName(Strategy::kUnclassified), "unclassified");
  EXPECT_STREQ(StuckName(Stuck::kNo), "no");
  EXPECT_STREQ(StuckName(Stuck::kTurning), "turning");
}

TEST(Measures, DoesNotAllocate) {
  Rng rng(3);
  const Track t = RandomEpisode(rng);
  const Path path = t.path();
  const EpisodeContext c = Pool();
  const long before = test_support::AllocationCount();
  const EpisodeMeasures m = Measure(path, c);
  EXPECT_EQ(test_support::AllocationCount(), before);
  EXPECT_GT(m.path_length, 0.0);
}

}  // namespace
}  // namespace navlab::measures
