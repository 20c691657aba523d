//! Collisions: whatever the actions, the robot never ends a step inside a landmark or outside
//! the walls, and it cannot tunnel through thin panels. The check below is an independent
//! re-implementation of the geometry (not `World::is_disk_free`).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use plan8_core::Action;
use plan8_sim_host::robot::ROBOT_RADIUS_M;
use plan8_sim_host::world::{
    Appearance, Landmark, LandmarkKind, Pattern, Rgb, Shape, WORLD_SIZE_M,
};
use plan8_sim_host::{Pose, Robot, World};
use proptest::prelude::*;

/// Slack for float rounding in metres (the robot keeps contact within a millimetre).
const EPS: f32 = 1e-4;

fn point_segment_distance(p: (f32, f32), a: (f32, f32), b: (f32, f32)) -> f32 {
    let (abx, aby) = (b.0 - a.0, b.1 - a.1);
    let t = (((p.0 - a.0) * abx + (p.1 - a.1) * aby) / (abx * abx + aby * aby)).clamp(0.0, 1.0);
    let (cx, cy) = (a.0 + t * abx - p.0, a.1 + t * aby - p.1);
    (cx * cx + cy * cy).sqrt()
}

/// True when a disk at `p` overlaps landmark `l` (by more than EPS).
fn overlaps(l: &Landmark, p: (f32, f32), r: f32) -> bool {
    match l.shape {
        Shape::Cylinder { radius_m } => {
            ((p.0 - l.x_m).powi(2) + (p.1 - l.y_m).powi(2)).sqrt() < radius_m + r - EPS
        }
        Shape::Box {
            half_length_m,
            half_width_m,
            yaw_rad,
        } => {
            let (s, c) = yaw_rad.sin_cos();
            let corner = |a: f32, b: f32| {
                (
                    l.x_m + c * a * half_length_m - s * b * half_width_m,
                    l.y_m + s * a * half_length_m + c * b * half_width_m,
                )
            };
            let k = [
                corner(1., 1.),
                corner(-1., 1.),
                corner(-1., -1.),
                corner(1., -1.),
            ];
            // Inside the rectangle (same side of all four edges)?
            let cross = |a: (f32, f32), b: (f32, f32)| {
                (b.0 - a.0) * (p.1 - a.1) - (b.1 - a.1) * (p.0 - a.0)
            };
            let signs: Vec<bool> = (0..4).map(|i| cross(k[i], k[(i + 1) % 4]) >= 0.0).collect();
            let inside = signs.iter().all(|&v| v) || signs.iter().all(|&v| !v);
            let dist = (0..4)
                .map(|i| point_segment_distance(p, k[i], k[(i + 1) % 4]))
                .fold(f32::INFINITY, f32::min);
            inside || dist < r - EPS
        }
    }
}

fn assert_valid(world: &World, pose: Pose) {
    let r = ROBOT_RADIUS_M;
    assert!(pose.is_finite(), "{pose:?}");
    assert!(
        pose.x_m >= r - EPS
            && pose.x_m <= WORLD_SIZE_M - r + EPS
            && pose.y_m >= r - EPS
            && pose.y_m <= WORLD_SIZE_M - r + EPS,
        "outside the walls: {pose:?}"
    );
    for (i, l) in world.landmarks().iter().enumerate() {
        assert!(
            !overlaps(l, (pose.x_m, pose.y_m), r),
            "inside landmark {i} ({:?}): {pose:?}",
            l.kind
        );
    }
}

fn any_action() -> impl Strategy<Value = Action> {
    // Beyond the bounds on purpose (they are clamped), plus the odd NaN/infinity.
    let component = prop_oneof![
        8 => -1.0f32..1.0,
        1 => Just(f32::NAN),
        1 => Just(f32::INFINITY),
    ];
    (component.clone(), component.clone(), component).prop_map(|(a, b, c)| Action::new(a, b, c))
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    #[test]
    fn robot_never_ends_inside_an_obstacle_or_outside_the_walls(
        seed in 0u64..1000,
        actions in prop::collection::vec(any_action(), 200..400),
    ) {
        let world = World::generate(seed);
        let mut robot = Robot::new(&world, world.spawn_pose(ROBOT_RADIUS_M).unwrap()).unwrap();
        for a in actions {
            robot.step(&world, a);
            assert_valid(&world, robot.pose());
        }
    }

    #[test]
    fn driving_at_a_wall_or_landmark_repeatedly_never_passes_it(
        seed in 0u64..1000,
        turn in -0.5f32..0.5,
    ) {
        // Full speed ahead with a slow turn: the robot keeps bumping into things.
        let world = World::generate(seed);
        let mut robot = Robot::new(&world, world.spawn_pose(ROBOT_RADIUS_M).unwrap()).unwrap();
        for i in 0..300 {
            let yaw = if i % 20 == 0 { turn * 4.0 } else { 0.0 };
            robot.step(&world, Action::new(0.5, 0.25 * (i as f32 * 0.1).sin(), yaw));
            assert_valid(&world, robot.pose());
        }
    }
}

#[test]
fn robot_cannot_tunnel_through_a_thin_panel() {
    let panel = Landmark {
        kind: LandmarkKind::Panel,
        x_m: 10.0,
        y_m: 10.0,
        shape: Shape::Box {
            half_length_m: 2.0,
            half_width_m: 0.01,
            yaw_rad: std::f32::consts::FRAC_PI_2,
        },
        height_m: 2.0,
        appearance: Appearance {
            primary: Rgb([200, 200, 200]),
            secondary: Rgb([0, 0, 0]),
            pattern: Pattern::Solid,
        },
        twin_of: None,
    };
    let world = World::from_landmarks(0, vec![panel]).unwrap();
    // 2 cm thick panel along north-south at x = 10; the robot drives east at full speed.
    let mut robot = Robot::new(&world, Pose::new(9.55, 10.0, 0.0)).unwrap();
    for _ in 0..10 {
        let o = robot.step(&world, Action::new(0.5, 0.0, 0.0));
        assert!(robot.pose().x_m < 10.0 - 0.01 - ROBOT_RADIUS_M + EPS);
        assert!(o.travelled_fraction <= 1.0);
    }
    assert!(robot.pose().x_m > 10.0 - 0.01 - ROBOT_RADIUS_M - 0.002);
}
