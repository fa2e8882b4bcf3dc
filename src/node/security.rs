//! SROS2 (DDS Security) on the ROS 2 conventions, as rcl reads them:
//! `ROS_SECURITY_ENABLE=true` turns it on; `ROS_SECURITY_STRATEGY=Enforce`
//! refuses to start without valid credentials (anything else is
//! Permissive: warn and run unsecured); `ROS_SECURITY_KEYSTORE=DIR` is the
//! keystore (`launch-scripts/make-keystore.sh` makes one); the enclave is
//! `ROS_SECURITY_ENCLAVE_OVERRIDE`, else `[node] enclave`, else
//! `/<node name>`, and its files are in `DIR/enclaves/<enclave>/` under
//! SROS2's names. RustDDS's builtin plugins (authentication, access
//! control, AES-GCM crypto) do the rest.

use std::path::{Path, PathBuf};

use crate::config::NodeSettings;

/// The files of an enclave, by SROS2's names (what RustDDS's
/// `with_ros_default_names` reads).
pub const ENCLAVE_FILES: [&str; 6] = ["identity_ca.cert.pem", "cert.pem", "key.pem", "permissions_ca.cert.pem", "governance.p7s", "permissions.p7s"];

/// What the environment asks for.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Security {
    Off,
    /// Credentials found: the enclave's name and directory, and the strategy.
    On { enclave: String, dir: PathBuf, enforce: bool },
}

/// Why security cannot be had: the file (or setting) and the reason.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("enclave {enclave}: {what}: {reason}")]
pub struct SecurityError {
    pub enclave: String,
    pub what: String,
    pub reason: String,
}

/// The enclave of a participant named `settings.name`.
pub fn enclave(settings: &NodeSettings, env: &dyn Fn(&str) -> Option<String>) -> String {
    env("ROS_SECURITY_ENCLAVE_OVERRIDE").filter(|e| !e.is_empty()).or_else(|| settings.enclave.clone()).unwrap_or_else(|| format!("/{}", settings.name))
}

/// Reads the conventions. `Err` only under Enforce (the node refuses to
/// start); under Permissive a missing credential is a warning (returned
/// beside `Off`).
pub fn resolve(settings: &NodeSettings, env: &dyn Fn(&str) -> Option<String>) -> Result<(Security, Option<SecurityError>), SecurityError> {
    if env("ROS_SECURITY_ENABLE").as_deref() != Some("true") {
        return Ok((Security::Off, None));
    }
    let enforce = env("ROS_SECURITY_STRATEGY").as_deref() == Some("Enforce");
    let enclave = enclave(settings, env);
    let fail = |what: String, reason: &str| SecurityError { enclave: enclave.clone(), what, reason: reason.to_string() };
    let found = match env("ROS_SECURITY_KEYSTORE").filter(|k| !k.is_empty()) {
        None => Err(fail("ROS_SECURITY_KEYSTORE".into(), "not set (the keystore directory; launch-scripts/make-keystore.sh makes one)")),
        Some(keystore) if !enclave.starts_with('/') => Err(fail(keystore, "an enclave is an absolute name, such as /freeplay")),
        Some(keystore) => {
            let dir = Path::new(&keystore).join("enclaves").join(enclave.trim_start_matches('/'));
            check_files(&dir).map_err(|(file, reason)| fail(file.display().to_string(), reason)).map(|()| dir)
        }
    };
    match found {
        Ok(dir) => Ok((Security::On { enclave, dir, enforce }, None)),
        Err(e) if enforce => Err(e),
        Err(e) => Ok((Security::Off, Some(e))),
    }
}

/// Every file of the enclave is there and readable.
fn check_files(dir: &Path) -> Result<(), (PathBuf, &'static str)> {
    if !dir.is_dir() {
        return Err((dir.to_path_buf(), "no such enclave directory in the keystore"));
    }
    for name in ENCLAVE_FILES {
        let file = dir.join(name);
        match std::fs::metadata(&file) {
            Ok(m) if m.is_file() => {}
            Ok(_) => return Err((file, "not a file")),
            Err(_) => return Err((file, "missing or unreadable (a dangling link?)")),
        }
        if std::fs::File::open(&file).is_err() {
            return Err((file, "unreadable"));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn env_of<'a>(vars: &'a [(&'a str, &'a str)]) -> impl Fn(&str) -> Option<String> + 'a {
        move |k| vars.iter().find(|(n, _)| *n == k).map(|(_, v)| v.to_string())
    }

    #[test]
    fn off_unless_enabled_exactly() {
        let s = NodeSettings::default();
        assert_eq!(resolve(&s, &env_of(&[])).unwrap().0, Security::Off);
        assert_eq!(resolve(&s, &env_of(&[("ROS_SECURITY_ENABLE", "1")])).unwrap().0, Security::Off);
    }

    #[test]
    fn enforce_without_a_keystore_names_what_is_missing_and_permissive_warns() {
        let s = NodeSettings::default();
        let e = resolve(&s, &env_of(&[("ROS_SECURITY_ENABLE", "true"), ("ROS_SECURITY_STRATEGY", "Enforce")])).unwrap_err();
        assert_eq!((e.enclave.as_str(), e.what.as_str()), ("/freeplay", "ROS_SECURITY_KEYSTORE"));
        let e = resolve(&s, &env_of(&[("ROS_SECURITY_ENABLE", "true"), ("ROS_SECURITY_STRATEGY", "Enforce"), ("ROS_SECURITY_KEYSTORE", "/nonexistent")])).unwrap_err();
        assert_eq!(e.what, "/nonexistent/enclaves/freeplay");
        let (sec, warning) = resolve(&s, &env_of(&[("ROS_SECURITY_ENABLE", "true"), ("ROS_SECURITY_KEYSTORE", "/nonexistent")])).unwrap();
        assert_eq!(sec, Security::Off);
        assert!(warning.unwrap().to_string().contains("no such enclave"));
    }

    #[test]
    fn the_enclave_is_the_override_then_the_setting_then_the_node_name() {
        let mut s = NodeSettings::default();
        assert_eq!(enclave(&s, &env_of(&[])), "/freeplay");
        s.enclave = Some("/fleet/a".into());
        assert_eq!(enclave(&s, &env_of(&[])), "/fleet/a");
        assert_eq!(enclave(&s, &env_of(&[("ROS_SECURITY_ENCLAVE_OVERRIDE", "/other")])), "/other");
    }

    #[test]
    fn a_missing_file_of_the_enclave_is_named() {
        let dir = std::env::temp_dir().join(format!("freeplay-sec-unit-{}", std::process::id()));
        let enclave = dir.join("enclaves/freeplay");
        std::fs::create_dir_all(&enclave).unwrap();
        for f in ENCLAVE_FILES.iter().filter(|f| **f != "permissions.p7s") {
            std::fs::write(enclave.join(f), "x").unwrap();
        }
        let ks = dir.display().to_string();
        let e = resolve(&NodeSettings::default(), &env_of(&[("ROS_SECURITY_ENABLE", "true"), ("ROS_SECURITY_STRATEGY", "Enforce"), ("ROS_SECURITY_KEYSTORE", &ks)])).unwrap_err();
        assert!(e.what.ends_with("enclaves/freeplay/permissions.p7s"), "{e}");
        std::fs::write(enclave.join("permissions.p7s"), "x").unwrap();
        let (sec, _) = resolve(&NodeSettings::default(), &env_of(&[("ROS_SECURITY_ENABLE", "true"), ("ROS_SECURITY_STRATEGY", "Enforce"), ("ROS_SECURITY_KEYSTORE", &ks)])).unwrap();
        assert!(matches!(sec, Security::On { enforce: true, .. }));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
