//! Shared helpers of the bench tests.
