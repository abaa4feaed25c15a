//! The `irle-simulator` command line, typed, so the launcher builds it as a value.

use irle_ipc::ServiceArgs;
use std::path::PathBuf;

/// Serve the RL-solver: (robot, w) -> (policy id, mu, Eval) for every robot of a building.
#[derive(Debug, Clone, PartialEq, clap::Parser, serde::Serialize)]
#[command(name = "irle-simulator", version)]
pub struct Args {
    /// The experiment, service limits and trace file.
    #[command(flatten)]
    #[serde(flatten)]
    pub service: ServiceArgs,
    /// A building file to serve instead of the embedded default.
    #[arg(long, value_name = "FILE", conflicts_with = "mdp")]
    pub building: Option<PathBuf>,
    /// Serve the general MDP FILE (docs/mdp-format.md) as the robot NAME instead of a
    /// building's robots; repeatable. Any number of features up to 64.
    #[arg(long, value_name = "NAME=FILE", value_parser = ModelArg::parse)]
    pub mdp: Vec<ModelArg>,
}

/// `NAME=FILE` of `--mdp`: a robot name and the MDP file served under it.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelArg {
    /// The robot name.
    pub name: String,
    /// The MDP file.
    pub path: PathBuf,
}

impl ModelArg {
    /// Parses `NAME=FILE`, with a valid robot name.
    pub fn parse(text: &str) -> Result<Self, String> {
        let (name, path) = text
            .split_once('=')
            .ok_or_else(|| format!("{text:?} is not NAME=FILE"))?;
        irle_common::RobotId::new(name).map_err(|e| format!("robot name {name:?}: {e}"))?;
        Ok(Self {
            name: name.to_string(),
            path: PathBuf::from(path),
        })
    }
}

/// The models of `--mdp` flags, by robot name, in the order given; a name given twice is an
/// error.
pub fn load_models(models: &[ModelArg]) -> Result<Vec<(String, crate::Mdp)>, crate::Error> {
    let mut loaded: Vec<(String, crate::Mdp)> = Vec::new();
    for ModelArg { name, path } in models {
        if loaded.iter().any(|(known, _)| known == name) {
            return Err(crate::Error::Invalid {
                file: "--mdp".into(),
                line: None,
                message: format!("the robot {name:?} is named twice"),
            });
        }
        loaded.push((name.clone(), crate::Mdp::from_file(path)?));
    }
    Ok(loaded)
}

impl serde::Serialize for ModelArg {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let path = self
            .path
            .to_str()
            .ok_or_else(|| serde::ser::Error::custom("the MDP path is not UTF-8"))?;
        serializer.collect_str(&format_args!("{}={path}", self.name))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;
    use irle_common::cli::CommandLine;

    #[test]
    fn the_flags_parse_back_into_the_same_arguments() {
        let mut args = Args::parse_from(["irle-simulator"]);
        args.service.experiment = "x--rel".into();
        args.service.trace = Some("/tmp/t.json".into());
        args.mdp = vec![ModelArg::parse("grid=/tmp/a b=c.toml").unwrap()];
        assert_eq!(args.reparse().unwrap(), args);
        let mut args = Args::parse_from(["irle-simulator"]);
        args.building = Some("/tmp/b.toml".into());
        assert_eq!(args.reparse().unwrap(), args);
    }
}
