//! The value enums of the command-line options that take one of a few names, so that `--help` lists them and
//! clap refuses others (the spellings accepted before stay accepted, as aliases).

use clap::ValueEnum;

/// `synth --scene`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum SceneArg {
    /// A textured table with objects, at object scale.
    Tabletop,
    /// A furnished room.
    Room,
    /// The room with a uniform white back wall (the textureless failure case).
    #[value(alias = "textureless_wall", alias = "textureless")]
    TexturelessWall,
    /// A building front (2 to 9 m), for the forward-facing trajectory.
    Facade,
    /// One object on a turntable, orbited closely.
    Turntable,
}

impl From<SceneArg> for nevstereo_synth::SceneKind {
    fn from(s: SceneArg) -> Self {
        match s {
            SceneArg::Tabletop => Self::Tabletop,
            SceneArg::Room => Self::Room,
            SceneArg::TexturelessWall => Self::TexturelessWall,
            SceneArg::Facade => Self::Facade,
            SceneArg::Turntable => Self::Turntable,
        }
    }
}

/// `synth --trajectory`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum TrajectoryArg {
    /// A full circle around the content, looking at it.
    Orbit,
    /// A smooth sequential sweep (video capture).
    Video,
    /// Forward-facing captures (LLFF-like).
    Forward,
}

impl From<TrajectoryArg> for nevstereo_synth::Trajectory {
    fn from(t: TrajectoryArg) -> Self {
        match t {
            TrajectoryArg::Orbit => Self::Orbit,
            TrajectoryArg::Video => Self::Video,
            TrajectoryArg::Forward => Self::Forward,
        }
    }
}

/// `--split` of `render` and `eval`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum SplitArg {
    /// Every frame.
    All,
    /// The training frames.
    Train,
    /// The held-out frames.
    Val,
}

impl SplitArg {
    /// The name as typed.
    pub fn as_str(self) -> &'static str {
        match self {
            SplitArg::All => "all",
            SplitArg::Train => "train",
            SplitArg::Val => "val",
        }
    }
}

impl std::fmt::Display for SplitArg {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// The global `--color`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ColorArg {
    /// Colour when stderr is a terminal and NO_COLOR is unset or empty.
    Auto,
    /// Always colour (even when redirected).
    Always,
    /// Never colour.
    Never,
}

/// Whether log lines and progress bars are coloured: `always`/`never` as said; `auto` when stderr is a terminal
/// and `NO_COLOR` is unset or empty (<https://no-color.org>).
pub fn use_color(choice: ColorArg, stderr_is_terminal: bool, no_color: Option<&str>) -> bool {
    match choice {
        ColorArg::Always => true,
        ColorArg::Never => false,
        ColorArg::Auto => stderr_is_terminal && no_color.is_none_or(str::is_empty),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn colour_follows_the_choice_the_terminal_and_no_color() {
        assert!(use_color(ColorArg::Auto, true, None));
        assert!(use_color(ColorArg::Auto, true, Some("")), "an empty NO_COLOR does not count");
        assert!(!use_color(ColorArg::Auto, true, Some("1")));
        assert!(!use_color(ColorArg::Auto, false, None), "redirected stderr");
        assert!(use_color(ColorArg::Always, false, Some("1")));
        assert!(!use_color(ColorArg::Never, true, None));
    }

    #[test]
    fn old_spellings_parse() {
        assert_eq!(SceneArg::from_str("textureless_wall", false).unwrap(), SceneArg::TexturelessWall);
        assert_eq!(SceneArg::from_str("textureless", false).unwrap(), SceneArg::TexturelessWall);
        assert_eq!(SceneArg::from_str("textureless-wall", false).unwrap(), SceneArg::TexturelessWall);
        assert_eq!(SplitArg::from_str("val", false).unwrap().as_str(), "val");
        assert!(TrajectoryArg::from_str("spiral", false).is_err());
    }
}
