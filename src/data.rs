//! Trajectory-sampled finite-horizon value data (paper §V-A).
