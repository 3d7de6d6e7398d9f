//! Simulated infrared frames of weld beads.
//!
//! For now this holds [`synthetic`], the benchmark scene of
//! `shared/bench/gen_images.py` ported to Rust, so that `beadtrack bench`
//! and the tests have realistic 16-bit frames of any size without Python.
//! The plate/camera/robot simulator of issue 3 grows beside it.

pub mod synthetic;
