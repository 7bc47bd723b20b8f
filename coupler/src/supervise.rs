//! The solver processes: spawned, watched, stopped (docs/design.md, "The handshake": "a peer that
//! died or hangs ends the run with a clear message naming it").

use schemas::solver::Role;
use std::io::{BufRead, BufReader, Write};
use std::os::unix::process::ExitStatusExt;
use std::path::PathBuf;
use std::process::{Child, ChildStderr, Command, Stdio};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

#[derive(Debug, thiserror::Error)]
pub enum SuperviseError {
    #[error("cannot start the {role} solver `{exe}`: {source}")]
    Spawn { role: Role, exe: String, source: std::io::Error },
    /// `how`: the exit status, and the last error line the solver printed.
    #[error("the {role} solver (`{exe}`, pid {pid}) {how}")]
    Exited { role: Role, exe: String, pid: u32, how: String },
}

/// One solver process.
#[derive(Debug)]
struct Solver {
    role: Role,
    exe: String,
    child: Child,
    /// The thread that forwards the solver's stderr; it returns the last error line.
    stderr: Option<JoinHandle<Option<String>>>,
}

impl Solver {
    /// How the solver ended: `status`, and the last error line it printed (read once it
    /// has exited: the pipe is then closed).
    fn how(&mut self, status: std::process::ExitStatus) -> String {
        let said = self.stderr.take().and_then(|h| h.join().ok().flatten());
        format!("{}{}", describe(status), said.map(|l| format!(", saying: {l}")).unwrap_or_default())
    }
}

/// Forwards a solver's stderr to ours line by line, each line whole and prefixed with the
/// role (two solvers' messages never run together), and keeps the last line that reports an
/// error (`error:`) without its `coupler: error: ` lead.
fn forward(role: Role, from: ChildStderr) -> std::io::Result<JoinHandle<Option<String>>> {
    std::thread::Builder::new().name(format!("{role}-stderr")).spawn(move || {
        let mut last = None;
        for line in BufReader::new(from).lines().map_while(Result::ok) {
            let _ = writeln!(std::io::stderr().lock(), "[{role}] {line}");
            if let Some(at) = line.find("error: ") {
                last = Some(line[at + "error: ".len()..].to_string());
            }
        }
        last
    })
}

/// Owns the solver processes; kills whatever is left when dropped.
#[derive(Debug, Default)]
pub struct Supervisor {
    solvers: Vec<Solver>,
}

/// How a process ended, in words.
fn describe(status: std::process::ExitStatus) -> String {
    match (status.code(), status.signal()) {
        (Some(c), _) => format!("exited with status {c}"),
        (None, Some(9)) => "was killed (SIGKILL)".to_string(),
        (None, Some(s)) => format!("was killed by signal {s}"),
        _ => "ended".to_string(),
    }
}

impl Supervisor {
    pub fn spawn(&mut self, role: Role, exe: &PathBuf, args: &[String]) -> Result<u32, SuperviseError> {
        let spawn_err = |source| SuperviseError::Spawn { role, exe: exe.display().to_string(), source };
        let mut child =
            Command::new(exe).args(args).stdin(Stdio::null()).stderr(Stdio::piped()).spawn().map_err(spawn_err)?;
        let stderr = child.stderr.take().map(|e| forward(role, e)).transpose().map_err(spawn_err)?;
        let pid = child.id();
        self.solvers.push(Solver { role, exe: exe.display().to_string(), child, stderr });
        Ok(pid)
    }

    pub fn pid(&self, role: Role) -> Option<u32> {
        self.solvers.iter().find(|s| s.role == role).map(|s| s.child.id())
    }

    /// An error if any solver has ended (at this point, any end is premature).
    pub fn check(&mut self) -> Result<(), SuperviseError> {
        for s in &mut self.solvers {
            if let Ok(Some(status)) = s.child.try_wait() {
                return Err(SuperviseError::Exited {
                    role: s.role,
                    exe: s.exe.clone(),
                    pid: s.child.id(),
                    how: s.how(status),
                });
            }
        }
        Ok(())
    }

    /// Waits up to `grace` for every solver to exit by itself, then kills the rest.
    /// Returns the solvers that had to be killed or exited with a failure.
    pub fn shutdown(&mut self, grace: Duration) -> Vec<String> {
        let deadline = Instant::now() + grace;
        let mut problems = Vec::new();
        for s in &mut self.solvers {
            loop {
                match s.child.try_wait() {
                    Ok(Some(status)) => {
                        if !status.success() {
                            let how = s.how(status);
                            problems.push(format!("{} solver {how}", s.role));
                        }
                        break;
                    }
                    Ok(None) if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(10)),
                    _ => {
                        let _ = s.child.kill();
                        let _ = s.child.wait();
                        problems.push(format!("{} solver did not exit within {grace:?}; killed", s.role));
                        break;
                    }
                }
            }
        }
        self.solvers.clear();
        problems
    }
}

impl Drop for Supervisor {
    fn drop(&mut self) {
        for s in &mut self.solvers {
            let _ = s.child.kill();
            let _ = s.child.wait();
        }
    }
}
