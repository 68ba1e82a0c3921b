//! The host networks (RAFT, PWC-Net, FlowFormer-lite) and their FocusFlow variants.

pub mod cce;
pub mod encoders;
pub mod flowformer;
pub mod fusion_init;
pub mod layers;
pub mod pwcnet;
pub mod raft;
