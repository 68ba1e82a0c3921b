//! Each network's original loss, the paper's CPCL and the mix loss.
