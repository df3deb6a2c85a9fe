// Helpers shared by the unit tests of the maze plugins (navlab/maze.h).
#ifndef NAVLAB_TESTS_TESTING_MAZE_TESTING_H_
#define NAVLAB_TESTS_TESTING_MAZE_TESTING_H_

#include <map>
#include <string>
#include <utility>
#include <vector>

#include "navlab/maze.h"
#include "navlab/params.h"

namespace navlab::test_support {

// Resolves `values` (with no source location) against a plugin's specs.
inline ParamSet Resolve(const std::string& owner,
                        const std::vector<ParamSpec>& specs,
                        const std::vector<Preset>& presets,
                        const std::map<std::string, ParamValue>& values) {
  std::map<std::string, UserValue> user;
  for (const auto& [name, value] : values) user[name] = UserValue{value, {}};
  return ResolveParams(owner, specs, presets, user);
}

// The observation a maze environment makes from `pose`.
template <typename Maze>
std::vector<float> ObserveAt(const Maze& env, maze::Pose pose) {
  std::vector<float> obs(2 * env.config().num_sight_lines);
  env.ObserveAt(pose, obs);
  return obs;
}

// The first sight line from `pose`: (distance, colour).
template <typename Maze>
std::pair<double, int> Look(const Maze& env, maze::Pose pose) {
  const std::vector<float> obs = ObserveAt(env, pose);
  return {obs[0], static_cast<int>(obs[1])};
}

}  // namespace navlab::test_support

#endif  // NAVLAB_TESTS_TESTING_MAZE_TESTING_H_
