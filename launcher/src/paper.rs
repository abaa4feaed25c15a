//! The values the paper prints (Tables II, III and IV), to show beside ours.
//!
//! They are reference data for the embedded default building only; nothing computes with them.

/// Robots in the paper's column order.
pub const ROBOTS: [&str; 3] = ["walker", "puller", "crawler"];
/// Objectives in the paper's row order.
pub const OBJECTIVES: [&str; 2] = ["w1", "w2"];

/// Table II: Eval of the optimal policy, `[objective][robot]`.
pub const TABLE2: [[f64; 3]; 2] = [[-0.852, -0.794, -0.745], [-0.774, -0.768, -0.681]];

/// Table III: learned average weights (walk, door, stair) and query counts, `[robot][objective]`.
pub const TABLE3: [[([f64; 3], usize); 2]; 3] = [
    [([-0.338, -0.333, -0.329], 3), ([-0.338, -0.333, -0.329], 3)],
    [
        ([-0.242, -0.375, -0.383], 28),
        ([-0.180, -0.507, -0.313], 15),
    ],
    [
        ([-0.162, -0.262, -0.576], 15),
        ([-0.127, -0.477, -0.396], 10),
    ],
];

/// Table IV: Eval under the objective of the policy learned by `[learned_by][objective]`, per robot.
pub const TABLE4: [[[f64; 3]; 2]; 3] = [
    [[-0.852, -0.801, -0.764], [-0.774, -0.870, -0.793]],
    [[-0.852, -0.794, -0.745], [-0.774, -0.768, -0.681]],
    [[-0.852, -0.794, -0.745], [-0.774, -0.774, -0.681]],
];

fn index(names: &[&str], name: &str) -> Option<usize> {
    names.iter().position(|n| *n == name)
}

/// The paper's Table II cell, if the names are the paper's.
pub fn table2(robot: &str, objective: &str) -> Option<f64> {
    Some(TABLE2[index(&OBJECTIVES, objective)?][index(&ROBOTS, robot)?])
}

/// The paper's Table III cell, if the names are the paper's.
pub fn table3(robot: &str, objective: &str) -> Option<([f64; 3], usize)> {
    Some(TABLE3[index(&ROBOTS, robot)?][index(&OBJECTIVES, objective)?])
}

/// The paper's Table IV cell, if the names are the paper's.
pub fn table4(learned_by: &str, objective: &str, evaluated_on: &str) -> Option<f64> {
    Some(
        TABLE4[index(&ROBOTS, learned_by)?][index(&OBJECTIVES, objective)?]
            [index(&ROBOTS, evaluated_on)?],
    )
}
