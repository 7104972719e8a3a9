//! Homographies and planar pose: normalised DLT, IPPE with both solutions, LM refinement, uncertainty, relative poses.
