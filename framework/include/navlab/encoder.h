// The observation-encoder interface.
//
// An encoder turns the observation of the stage before it (the environment,
// or the previous encoder of a chain) into the vector the agent sees. Its
// output layout is fixed at construction from the input layout, which the
// factory receives in EncoderContext.
#ifndef NAVLAB_ENCODER_H_
#define NAVLAB_ENCODER_H_

#include <span>

#include "navlab/environment.h"
#include "navlab/export.h"
#include "navlab/state.h"

namespace navlab {

class NAVLAB_API ObservationEncoder {
 public:
  virtual ~ObservationEncoder() = default;

  // The layout of Encode's output; its size is the output size.
  virtual const ObservationSpec& output_spec() const = 0;

  // Called at every episode start, before the first Encode of the episode.
  // Stateless encoders ignore it.
  virtual void Reset() {}

  // Encodes `input` (input_spec().size() values) into `output`
  // (output_spec().size() values). `previous_action` is the action that led
  // to this observation, or -1 for the first observation of an episode.
  virtual void Encode(std::span<const float> input, int previous_action,
                      std::span<float> output) = 0;

  // Resuming an interrupted run (navlab/state.h): SaveState writes, at an
  // episode boundary, everything later episodes depend on (state
  // that Reset does not clear, such as a noise stream);
  // LoadState restores it into an instance built afresh with the same
  // parameters and seeds, after which it must behave exactly as the saved
  // one would have, bit for bit. The defaults throw NotResumableError (the
  // runner then reruns the trial from its start on resume); a plugin that
  // keeps nothing between episodes overrides both with empty bodies.
  virtual void SaveState(StateWriter& out) const;
  virtual void LoadState(const StateReader& in);
};

}  // namespace navlab

#endif  // NAVLAB_ENCODER_H_
