//! The project's experiments, built on training and evaluation: the demo (the paper's core
//! comparison in minutes), the study (the paper's tables over seeds), the tiny recipe they
//! share, and the bookkeeping of their runs.

pub mod demo;
pub mod demo_pictures;
pub mod demo_plan;
pub mod demo_report;
pub mod mechanism;
pub mod runs;
pub mod study;
pub mod study_cells;
pub mod study_paper;
pub mod study_plan;
pub mod study_report;
pub mod study_schedule;
pub mod study_split;
pub mod study_tables;
pub mod tiny;
