//! Generic branch-and-bound engine over boxes (built with the baseline).
