//! The host networks (RAFT, PWC-Net, FlowFormer-lite) and their FocusFlow variants.
