//! Synthetic traffic: the vehicles the simulator plays, with their ground truth.
