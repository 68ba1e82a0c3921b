//! `Raft::forward_final`, the inference path: only the last iteration is upsampled.

use focusflow::autograd::params::ParamStore;
use focusflow::autograd::Tape;
use focusflow::nets::raft::{Raft, RaftConfig, RaftInput};
use ndarray::{ArrayD, IxDyn};
use rand::{rngs::StdRng, Rng, SeedableRng};

/// Inference upsamples only the last iteration, and that flow is the one `forward` gives.
#[test]
fn forward_final_equals_the_last_prediction() {
    let store = ParamStore::<f32>::new(3);
    let raft = Raft::new(&store.root(), RaftConfig::raft());
    let tape = Tape::no_grad();
    let ctx = store.ctx(&tape, false);
    let img = |seed: u64| {
        let mut rng = StdRng::seed_from_u64(seed);
        ArrayD::from_shape_simple_fn(IxDyn(&[1, 3, 32, 40]), || rng.gen_range(0.0..255.0f32))
    };
    let input = RaftInput {
        image1: img(1),
        image2: img(2),
        mask1: None,
        mask2: None,
        iters: 3,
        flow_init: None,
    };
    let all = raft.forward(&ctx, &input).expect("forward");
    let last = raft.forward_final(&ctx, &input).expect("forward_final");
    assert_eq!(all.predictions.len(), 3);
    assert_eq!(last.predictions.len(), 1);
    assert_eq!(last.lowres.len(), 3);
    assert_eq!(all.predictions[2].value(), last.predictions[0].value());
}
