//! The scripted expert solves the task with every tool variant (a small sample here; the
//! full figure is `corvid expert --episodes 100`).

use corvid_env::{expert, Env, ToolChoice, ToolKind};

#[test]
fn expert_succeeds_with_every_tool() {
    for kind in ToolKind::ALL {
        let mut env = Env::new(ToolChoice::Fixed(kind));
        let wins = (0..40)
            .filter(|&s| {
                expert::run_episode(&mut env, 1000 + s, false)
                    .unwrap()
                    .success
            })
            .count();
        // `corvid expert --episodes 100` gives 91–95 %; these held-out seeds gave 85–95 %.
        assert!(wins >= 32, "{kind:?}: {wins} of 40");
    }
}
