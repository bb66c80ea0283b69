//! DMP files.
