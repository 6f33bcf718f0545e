//! Spec front end (being written).
