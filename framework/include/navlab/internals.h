// Introspection: what an agent reports about how it chose an action, for
// `navlab eval --attention` and `navlab eval --hidden` (attention.csv,
// hidden.csv).
//
// The contract, for an agent plugin:
//
//  1. Declare the kinds it reports in its descriptor,
//     `PluginDescriptor::records` (navlab/plugin.h). The host refuses a flag
//     for an agent that does not declare its kind, naming the agents that
//     do, before anything runs.
//  2. Override Agent::SetRecorder (navlab/agent.h): keep the pointer (it is
//     not owned; null stops recording). While it is set, every Act that
//     computes action values reports, before it returns, the internals of the
//     pass whose values ActionValues() returns:
//       OnAttention(layer, head, weights), once per layer and head (0-based,
//         in any order): the attention weights of the query that chooses the
//         action over the keys of the agent's context, oldest first, the
//         current observation last; one float per key, summing to 1;
//       OnHidden(state), once: the recurrent state the values were computed
//         from (for an LSTM its h, not c); the same size at every call.
//     Report every kind declared; the recorder ignores those it was not asked
//     for. The spans need only live during the call.
//  3. Recording must not change anything the agent computes: no extra draw
//     from a random stream, the same arithmetic. Without a recorder, Act must
//     not pay more than a test of the pointer (no allocation, no copy).
//
// Agents built on rl::DqnAgent hand the recorder to their network
// (rl::QNetwork::recorder()), whose Act reports; see plugins/agents/dtqn
// (attention) and plugins/agents/drqn (hidden).
#ifndef NAVLAB_INTERNALS_H_
#define NAVLAB_INTERNALS_H_

#include <span>

#include "navlab/export.h"

namespace navlab {

// The kinds of internals an agent reports.
struct NAVLAB_API InternalsKinds {
  bool attention = false;  // OnAttention: attention weights per layer and head
  bool hidden = false;     // OnHidden: a recurrent state

  bool operator==(const InternalsKinds&) const = default;
};

// Receives an agent's internals during Act (the host implements it).
class NAVLAB_API InternalsRecorder {
 public:
  virtual ~InternalsRecorder() = default;

  // The weights of layer `layer`'s head `head` (both from 0): the acting
  // query over the context's keys, oldest first, the current observation's
  // key last.
  virtual void OnAttention(int layer, int head,
                           std::span<const float> weights) = 0;

  // The recurrent state behind the action values (h for an LSTM).
  virtual void OnHidden(std::span<const float> state) = 0;
};

}  // namespace navlab

#endif  // NAVLAB_INTERNALS_H_
