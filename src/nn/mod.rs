//! The hand-written CNN-BiLSTM engine: explicit forward and backward passes over
//! flat buffers, no autograd.
