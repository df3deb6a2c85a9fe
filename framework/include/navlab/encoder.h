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
};

}  // namespace navlab

#endif  // NAVLAB_ENCODER_H_
