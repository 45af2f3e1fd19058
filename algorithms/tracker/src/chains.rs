//! Generated models for tests and benchmarks: serial chains and trees of
//! revolute joints.

use skelstream_model::Model;

/// A chain of `joints` revolute joints (links of `link` px, limits ±150°)
/// from the base, one effector at its end.
pub fn chain(joints: usize, link: f64) -> Model {
    tree(1, joints, link)
}

/// `branches` chains of `per_branch` revolute joints each, all from the
/// base at evenly spread angles, an effector at the end of each.
pub fn tree(branches: usize, per_branch: usize, link: f64) -> Model {
    let mut s = String::from("name = \"tree\"\n[base]\nposition = [640.0, 360.0]\nangle = 0.0\n");
    for b in 0..branches {
        for j in 0..per_branch {
            s += &format!(
                "[[joint]]\nname = \"b{b}j{j}\"\nkind = \"revolute\"\nlink = [{link}, 0.0]\nlimits = [-150.0, 150.0]\n"
            );
            s += &format!(
                "initial = {}\n",
                if j == 0 {
                    // Evenly spread, inside the limits: -135, -45, 45, 135 for four.
                    if branches == 1 {
                        0.0
                    } else {
                        -180.0 + 360.0 * (b as f64 + 0.5) / branches as f64
                    }
                } else {
                    10.0
                }
            );
            if j > 0 {
                s += &format!("parent = \"b{b}j{}\"\n", j - 1);
            }
        }
        s += &format!(
            "[[effector]]\nname = \"end{b}\"\njoint = \"b{b}j{}\"\n",
            per_branch - 1
        );
    }
    Model::from_toml(&s).expect("generated models are valid")
}
