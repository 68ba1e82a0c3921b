//! Datasets on disk, their file formats, augmentation and key-point detection. No tape here.

pub mod augment;
pub mod datasets;
pub mod io;
pub mod keypoints;
pub mod loader;
pub mod synthetic;
pub mod synthetic_texture;
