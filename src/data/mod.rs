//! Datasets on disk, their file formats, augmentation and key-point detection. No tape here.

pub mod io;
pub mod keypoints;
