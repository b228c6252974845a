//! The pure part of `camera-v4l`, always built and tested: finding the bright marker in a grey
//! frame ([`detect`]) and the plane homography from image pixels to the xoz plane
//! ([`homography`]).

pub mod detect;
pub mod homography;
