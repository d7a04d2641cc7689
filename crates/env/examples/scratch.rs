use corvid_env::{expert::Expert, Env, ToolChoice, ToolKind};
fn main() {
    let n: u64 = std::env::args()
        .nth(1)
        .map(|a| a.parse().unwrap())
        .unwrap_or(20);
    let verbose = std::env::args().nth(2).is_some();
    for k in ToolKind::ALL {
        let mut env = Env::new(ToolChoice::Fixed(k));
        let mut steps = vec![];
        let mut succ = 0;
        let mut hist = std::collections::BTreeMap::new();
        for s in 0..n {
            let (_, mut info) = env.reset(Some(s), None).unwrap();
            let shape = env.tool_shape().unwrap().clone();
            let mut ex = Expert::new();
            let mut lost = false;
            let mut ever = false;
            loop {
                let a = ex.act(&info, &shape);
                let st = env.step(&a).unwrap();
                info = st.info;
                if info.grasping {
                    ever = true;
                }
                lost = ever && !info.grasping;
                if st.terminated || st.truncated {
                    break;
                }
            }
            if info.success {
                succ += 1;
                steps.push(info.step);
            } else {
                let key = format!("{:?}{}", ex.phase(), if lost { "-lost" } else { "" });
                *hist.entry(key.clone()).or_insert(0) += 1;
                if verbose {
                    println!("  seed {s} {key} obj {:?}", info.points.object);
                }
            }
        }
        steps.sort();
        let med = steps.get(steps.len() / 2).copied().unwrap_or(0);
        println!(
            "{:?}: success {}/{} median {} fails {:?}",
            k, succ, n, med, hist
        );
    }
}
