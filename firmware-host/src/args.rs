//! Command-line values that `plan8-planner` and `plan8-sim` both take: an action or a spread
//! `DX,DY,DYAW`, and the goal prior's spread or `off`. Each parser returns the message clap
//! prints for a value it cannot use.

use plan8_core::Action;

/// `--goal-prior`: the prior's spread `DX,DY,DYAW`, or `None` for `off`. A type of its own so
/// that an optional flag can hold it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GoalPrior(pub Option<Action>);

/// `DX,DY,DYAW`: three finite numbers (metres, metres, radians).
pub fn parse_action(s: &str) -> Result<Action, String> {
    let v: Vec<f32> = s
        .split(',')
        .map(|x| x.trim().parse::<f32>())
        .collect::<Result<_, _>>()
        .map_err(|e| format!("`{s}`: expected DX,DY,DYAW, three numbers ({e})"))?;
    match v[..] {
        [dx, dy, dyaw] if v.iter().all(|x| x.is_finite()) => Ok(Action::new(dx, dy, dyaw)),
        _ => Err(format!("`{s}`: expected DX,DY,DYAW, three finite numbers")),
    }
}

/// `DX,DY,DYAW` of a spread (standard deviations): three finite numbers, none negative.
pub fn parse_spread(s: &str) -> Result<Action, String> {
    let a = parse_action(s)?;
    if a.dx_m < 0.0 || a.dy_m < 0.0 || a.dyaw_rad < 0.0 {
        return Err(format!("`{s}`: a standard deviation cannot be negative"));
    }
    Ok(a)
}

/// `--goal-prior`: a spread (see [`parse_spread`]) or `off`.
pub fn parse_goal_prior(s: &str) -> Result<GoalPrior, String> {
    if s == "off" {
        return Ok(GoalPrior(None));
    }
    parse_spread(s)
        .map(|a| GoalPrior(Some(a)))
        .map_err(|e| format!("{e} (or `off`)"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn actions_spreads_and_priors_parse_and_bad_values_say_why() {
        assert_eq!(parse_action(" -0.5, 1,2 "), Ok(Action::new(-0.5, 1.0, 2.0)));
        for bad in ["", "1,2", "1,2,3,4", "a,b,c", "1,inf,0", "NaN,0,0"] {
            let e = parse_action(bad).unwrap_err();
            assert!(e.contains("expected DX,DY,DYAW"), "{bad}: {e}");
        }
        assert_eq!(parse_spread("0,0.1,0.2"), Ok(Action::new(0.0, 0.1, 0.2)));
        let e = parse_spread("0.1,-0.1,0.2").unwrap_err();
        assert!(e.contains("cannot be negative"), "{e}");
        assert_eq!(parse_goal_prior("off"), Ok(GoalPrior(None)));
        assert_eq!(
            parse_goal_prior("0.1,0.1,0.1"),
            Ok(GoalPrior(Some(Action::new(0.1, 0.1, 0.1))))
        );
        let e = parse_goal_prior("-1,0,0").unwrap_err();
        assert!(
            e.contains("cannot be negative") && e.contains("`off`"),
            "{e}"
        );
        assert!(parse_goal_prior("Off").is_err());
    }
}
