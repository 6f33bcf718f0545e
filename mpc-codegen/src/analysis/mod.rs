//! Control-theory analysis (being written).
