//! ReLU MLP with hand-written forward/backward passes and Adam.
