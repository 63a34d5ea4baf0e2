//! `dosverify deps`: the Debian packages the build needs (or, with `--runtime`, what the built
//! binary needs to run), from the one list: `scripts/deps.sh`, compiled into the binary and run
//! with bash, so an installed tool answers what a machine or an image lacks without a clone.

use crate::error::CliError;

/// `scripts/deps.sh` as shipped with this binary (the one list of system packages).
pub const DEPS_SCRIPT: &str = include_str!("../../scripts/deps.sh");

#[derive(clap::Args, Debug)]
pub struct DepsArgs {
    /// The run-time packages (shared libraries and a font: the container's runtime image)
    /// instead of the build packages.
    #[arg(long)]
    pub runtime: bool,
    /// Install what is missing (apt-get; needs root) instead of only reporting it.
    #[arg(long, conflicts_with_all = ["list", "script"])]
    pub install: bool,
    /// Print the package names, one a line (e.g. for `apt-get install $(dosverify deps --list)`).
    #[arg(long, conflicts_with = "script")]
    pub list: bool,
    /// Print the script itself (`scripts/deps.sh` of this version).
    #[arg(long)]
    pub script: bool,
}

/// Without an option: report (exit 0 when every package is present, 1 with the list of the
/// missing ones). The script decides per package with `dpkg-query`.
pub fn run(args: &DepsArgs) -> Result<(), CliError> {
    if args.script {
        print!("{DEPS_SCRIPT}");
        return Ok(());
    }
    let mut script_args: Vec<&str> = Vec::new();
    if args.runtime {
        script_args.push("--runtime");
    }
    if args.list {
        script_args.push("--list");
    } else if !args.install {
        script_args.push("--check");
    }
    // `bash -c SCRIPT NAME ARGS…`: the script gets its arguments and `$0`, and stdin stays free
    // for apt-get.
    let status = std::process::Command::new("bash")
        .arg("-c")
        .arg(DEPS_SCRIPT)
        .arg("dosverify-deps")
        .args(&script_args)
        .status()
        .map_err(|e| {
            CliError::Failed(format!(
                "deps: cannot run bash ({e}); the packages are in `dosverify deps --script`"
            ))
        })?;
    match status.code() {
        Some(0) => Ok(()),
        Some(2) => Err(CliError::Input(crate::error::InputError::new(
            "deps",
            "",
            "bad option for the package script",
        ))),
        _ => Err(CliError::Failed(if args.install {
            "deps: could not install the system packages (see above)".into()
        } else {
            "deps: system packages missing (see above; `dosverify deps --install` as root)".into()
        })),
    }
}

/// The package names of one array of the script (`build_packages=(…)` or `runtime_packages=(…)`).
#[cfg(test)]
fn packages(array: &str) -> Vec<String> {
    let head = format!("{array}=(");
    DEPS_SCRIPT
        .lines()
        .find_map(|l| l.strip_prefix(head.as_str()))
        .and_then(|rest| rest.split(')').next())
        .map(|list| list.split_whitespace().map(String::from).collect())
        .unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The README spells the lists out for a machine without a clone; they must be the script's.
    #[test]
    fn the_readme_lists_the_scripts_packages() {
        let build = packages("build_packages");
        let runtime = packages("runtime_packages");
        assert!(build.contains(&"cmake".to_string()) && runtime.contains(&"libopenblas0".into()));
        let readme = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/README.md"))
            .expect("README.md");
        let apt = "sudo apt-get install -y --no-install-recommends ";
        let line = readme
            .lines()
            .find_map(|l| l.strip_prefix(apt))
            .expect("the README's apt-get line");
        assert_eq!(line.split_whitespace().collect::<Vec<_>>(), build);
        // The runtime list is quoted in the "Install" section (it wraps), before ", and `git`".
        let flat = readme.split_whitespace().collect::<Vec<_>>().join(" ");
        let without_git: Vec<&str> = runtime
            .iter()
            .map(String::as_str)
            .filter(|p| *p != "git")
            .collect();
        assert!(
            flat.contains(&format!("(`{}`, and `git`", without_git.join(" "))),
            "README's runtime list differs from {runtime:?}"
        );
    }
}
