//! Across hosts: two "hosts" made by the test itself, each a network
//! namespace joined to the other by a veth pair on a subnet only they use
//! (10.213.x.0/24), with a private /dev/shm and iceoryx2 directory each (a
//! mount namespace), so that what crosses between them is DDS over that
//! link and nothing else. Removed afterwards, also when an assertion fails.
//!
//! - The node on host A with `discovery_range = "subnet"`, an independent
//!   Cyclone DDS peer on host B: states reach the peer, and the peer's
//!   airspeeds (a NaN and a negative one among them) reach the node.
//! - A fleet sharded across the hosts: one node per host, each with its own
//!   surfaces. One peer on host B sees and flies every surface, and
//!   `freeplay monitor` on each host shows its own surfaces only.
//! - Zenoh: the router (eclipse-zenoh in router mode) and an rmw_zenoh-style
//!   client on host B, the node on host A connected to the router across
//!   the link: the client finds the node by its tokens, reads its states
//!   and flies it.
//!
//! Needs root (or CAP_NET_ADMIN and CAP_SYS_ADMIN) and iproute2, as CI has
//! here. Bounded in time; every process is ended by PID.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

mod common;
use common::{python, wait_bounded, Guard};

fn ip(args: &[&str]) {
    let out = Command::new("ip").args(args).output().expect("iproute2 `ip` runs");
    assert!(out.status.success(), "ip {}: {}", args.join(" "), String::from_utf8_lossy(&out.stderr));
}

/// One host: a network namespace with its end of the veth pair, and a
/// holder process that owns a mount namespace with a private /dev/shm and
/// iceoryx2 directory. Commands run inside both (`nsenter`).
struct Host {
    netns: String,
    interface: String,
    /// Its address on the link.
    address: String,
    holder: Child,
}

impl Host {
    fn command(&self, program: impl AsRef<std::ffi::OsStr>) -> Command {
        let mut c = Command::new("nsenter");
        c.arg(format!("--target={}", self.holder.id())).args(["--mount", "--net", "--"]).arg(program);
        // Inside the namespace the subnet is the veth link and nothing else:
        // the loopback-only override of the caller's environment is lifted here.
        c.env_remove("ROS_AUTOMATIC_DISCOVERY_RANGE").env_remove("ROS_LOCALHOST_ONLY");
        c.env("CYCLONEDDS_URI", format!(r#"<General><Interfaces><NetworkInterface name="{}"/></Interfaces></General>"#, self.interface));
        c
    }
}

/// Two hosts joined by a veth pair; both namespaces are deleted on drop.
struct TwoHosts {
    hosts: Vec<Host>,
}

impl TwoHosts {
    fn new(tag: &str) -> Self {
        let id = std::process::id() % 100_000;
        let subnet = 20 + (id + tag.len() as u32 * 7) % 200;
        let names: Vec<String> = ["a", "b"].iter().map(|h| format!("fp{tag}{h}{id}")).collect();
        let links: Vec<String> = ["a", "b"].iter().map(|h| format!("fv{tag}{h}{id}")).collect();
        let mut made = TwoHosts { hosts: Vec::new() };
        // Whatever an earlier, killed run of this PID left.
        for n in &names {
            let _ = Command::new("ip").args(["netns", "del", n]).stderr(Stdio::null()).status();
        }
        for n in &names {
            ip(&["netns", "add", n]);
        }
        // From here a failure still deletes both (Drop of the half-made pair).
        let guard = NamespaceGuard(names.clone());
        ip(&["link", "add", &links[0], "type", "veth", "peer", "name", &links[1]]);
        for (i, (n, l)) in names.iter().zip(&links).enumerate() {
            let address = format!("10.213.{subnet}.{}", i + 1);
            ip(&["link", "set", l, "netns", n]);
            ip(&["-n", n, "link", "set", "lo", "up"]);
            ip(&["-n", n, "addr", "add", &format!("{address}/24"), "dev", l]);
            ip(&["-n", n, "link", "set", l, "up"]);
            // SPDP multicast goes out on the link (there is no default route).
            ip(&["-n", n, "route", "add", "224.0.0.0/4", "dev", l]);
            let mut holder = Command::new("ip")
                .args(["netns", "exec", n, "unshare", "--mount", "--propagation", "private", "sh", "-c"])
                .arg("mount -t tmpfs fp-shm /dev/shm && mkdir -p /tmp/iceoryx2 && mount -t tmpfs fp-iox /tmp/iceoryx2 && echo ready && exec sleep 600")
                .stdout(Stdio::piped())
                .stderr(Stdio::piped())
                .spawn()
                .expect("the host's holder starts");
            let mut line = String::new();
            BufReader::new(holder.stdout.take().unwrap()).read_line(&mut line).unwrap();
            assert_eq!(line.trim(), "ready", "the host's private mounts: {:?}", holder.wait_with_output().map(|o| String::from_utf8_lossy(&o.stderr).to_string()));
            made.hosts.push(Host { netns: n.clone(), interface: l.clone(), address, holder });
        }
        std::mem::forget(guard);
        made
    }
}

struct NamespaceGuard(Vec<String>);

impl Drop for NamespaceGuard {
    fn drop(&mut self) {
        for n in &self.0 {
            let _ = Command::new("ip").args(["netns", "del", n]).status();
        }
    }
}

impl Drop for TwoHosts {
    fn drop(&mut self) {
        for h in &mut self.hosts {
            let _ = h.holder.kill();
            let _ = h.holder.wait();
        }
        drop(NamespaceGuard(self.hosts.iter().map(|h| h.netns.clone()).collect()));
    }
}

fn freeplay_in(host: &Host) -> Command {
    host.command(env!("CARGO_BIN_EXE_freeplay"))
}

fn log(dir: &Path, name: &str) -> Stdio {
    Stdio::from(std::fs::File::create(dir.join(name)).unwrap())
}

fn read(dir: &Path, name: &str) -> String {
    std::fs::read_to_string(dir.join(name)).unwrap_or_default()
}

fn node_config(dir: &Path, name: &str, surfaces: &[&str]) -> PathBuf {
    let mut text = format!("[node]\nname = \"{name}\"\ndiscovery_range = \"subnet\"\nstate_decimation = 10\n\n");
    for s in surfaces {
        text.push_str(&format!("[[fleet.surfaces]]\nname = \"{s}\"\nstiffness = \"freeplay:0.3\"\n\n"));
    }
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, text).unwrap();
    path
}

fn interrupt(child: &Child) {
    // SAFETY: sending a signal to our own child process.
    unsafe {
        libc::kill(child.id() as i32, libc::SIGINT);
    }
}

/// `freeplay run` on `host` with the surfaces given, logging to `<name>.out/.err`.
fn spawn_node(host: &Host, dir: &Path, name: &str, surfaces: &[&str], domain: &str) -> Guard {
    let config = node_config(dir, name, surfaces);
    let child = freeplay_in(host)
        .args(["run", "--no-record", "--config"])
        .arg(&config)
        .env("ROS_DOMAIN_ID", domain)
        .stdout(log(dir, &format!("{name}.out")))
        .stderr(log(dir, &format!("{name}.err")))
        .spawn()
        .unwrap();
    Guard(child)
}

/// A Python peer (`tests/interop/<script>`) on `host`, its report to `<name>.json`.
fn spawn_peer(host: &Host, py: &Path, script: &str, args: &[&str], dir: &Path, name: &str) -> Guard {
    let child = host
        .command(py)
        .arg(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/interop").join(script))
        .args(args)
        .arg("--out")
        .arg(dir.join(format!("{name}.json")))
        .stdout(log(dir, &format!("{name}.out")))
        .stderr(log(dir, &format!("{name}.err")))
        .spawn()
        .unwrap();
    Guard(child)
}

fn check_python(py: &Path) {
    let check = Command::new(py).args(["-c", "import cyclonedds"]).output();
    assert!(matches!(&check, Ok(o) if o.status.success()), "the Cyclone DDS peer needs {} with `cyclonedds` (launch-scripts/test.sh)", py.display());
}

#[test]
fn the_node_and_a_cyclone_peer_on_two_hosts_talk_both_ways() {
    let py = python();
    check_python(&py);
    let net = TwoHosts::new("p");
    let dir = std::env::temp_dir().join(format!("freeplay-two-hosts-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let domain = (30 + std::process::id() % 150).to_string();
    let mut node = spawn_node(&net.hosts[0], &dir, "freeplay", &["stabilator"], &domain);
    let mut peer = spawn_peer(&net.hosts[1], &py, "cyclone_peer.py", &["--domain", &domain, "--surface", "stabilator"], &dir, "peer");
    let status = wait_bounded(&mut peer.0, Duration::from_secs(90), "the peer on host B");
    assert!(status.success(), "peer: {}\nnode: {}", read(&dir, "peer.err"), read(&dir, "freeplay.err"));
    interrupt(&node.0);
    let node_status = wait_bounded(&mut node.0, Duration::from_secs(20), "the node on host A, after SIGINT,");
    assert!(node_status.success(), "node: {}", read(&dir, "freeplay.err"));
    let report: serde_json::Value = serde_json::from_str(&read(&dir, "peer.json")).unwrap();
    let states = report["states"].as_array().unwrap();
    // Host A to host B: the node's states.
    assert!(states.len() > 100, "{} states crossed from host A", states.len());
    // Host B to host A: every accepted airspeed is flown, the refused never.
    let airspeeds: Vec<f64> = states.iter().filter_map(|s| s["airspeed"].as_f64()).collect();
    for u in [40.0, 60.0, 70.0] {
        assert!(airspeeds.contains(&u), "airspeed {u} sent from host B is flown on host A");
    }
    assert!(airspeeds.iter().all(|u| u.is_finite() && *u >= 0.0));
    assert!(states.iter().any(|s| s["command"].as_f64() == Some(0.02)), "the command crossed too");
    let refused = report["diagnostics"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|d| d["values"]["inputs_rejected"].as_str().and_then(|v| v.parse::<u64>().ok()))
        .max()
        .unwrap_or(0);
    assert!(refused >= 2, "the NaN and the negative airspeed are refused and counted: {refused}");
    drop(net);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_fleet_sharded_across_two_hosts_is_seen_whole_and_monitored_per_host() {
    let py = python();
    check_python(&py);
    let net = TwoHosts::new("f");
    let dir = std::env::temp_dir().join(format!("freeplay-two-hosts-fleet-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let domain = (30 + (std::process::id() + 71) % 150).to_string();
    let shards = [("freeplay_a", vec!["left", "left_outboard"]), ("freeplay_b", vec!["right"])];
    let mut nodes: Vec<Guard> = shards.iter().zip(&net.hosts).map(|((name, surfaces), host)| spawn_node(host, &dir, name, surfaces, &domain)).collect();
    // Each host's monitor (iceoryx2, shared memory: the host's own) shows
    // its own surfaces only.
    for ((name, surfaces), host) in shards.iter().zip(&net.hosts) {
        let out = freeplay_in(host).args(["monitor", "--once", "--json", "--wait", "20"]).env("ROS_DOMAIN_ID", &domain).output().unwrap();
        assert!(out.status.success(), "monitor on {name}'s host: {}", String::from_utf8_lossy(&out.stderr));
        let snapshot: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        let mut shown: Vec<String> = snapshot["surfaces"].as_array().unwrap().iter().map(|s| s["name"].as_str().unwrap().to_string()).collect();
        shown.sort();
        let mut own: Vec<String> = surfaces.iter().map(|s| s.to_string()).collect();
        own.sort();
        assert_eq!(shown, own, "monitor on {name}'s host: {snapshot}");
    }
    // One peer on host B sees every surface of both nodes and flies them all.
    let all: Vec<&str> = shards.iter().flat_map(|(_, s)| s.iter().copied()).collect();
    let surfaces = all.join(",");
    let mut peer = spawn_peer(&net.hosts[1], &py, "fleet_peer.py", &["--domain", &domain, "--surfaces", &surfaces, "--airspeed", "55.5", "--hold", "2"], &dir, "fleet");
    let status = wait_bounded(&mut peer.0, Duration::from_secs(90), "the fleet peer on host B");
    assert!(status.success(), "peer: {}\na: {}\nb: {}", read(&dir, "fleet.err"), read(&dir, "freeplay_a.err"), read(&dir, "freeplay_b.err"));
    for node in &mut nodes {
        interrupt(&node.0);
        let s = wait_bounded(&mut node.0, Duration::from_secs(20), "a node, after SIGINT,");
        assert!(s.success());
    }
    let report: serde_json::Value = serde_json::from_str(&read(&dir, "fleet.json")).unwrap();
    for s in &all {
        let states = report["states"][s].as_array().unwrap();
        assert!(report["seen_before_sending"][s].as_u64().unwrap() > 0, "{s} was seen by the peer on host B");
        assert!(states.iter().any(|m| m["airspeed"].as_f64() == Some(55.5)), "{s} flies the airspeed sent from host B ({} states)", states.len());
        assert!(states.iter().all(|m| m["frame_id"].as_str() == Some(s)), "{s}: states carry their surface's frame");
    }
    drop(net);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn over_zenoh_the_router_on_one_host_and_the_node_on_the_other() {
    let py = python();
    let net = TwoHosts::new("z");
    let dir = std::env::temp_dir().join(format!("freeplay-two-hosts-zenoh-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let domain = (30 + (std::process::id() + 11) % 150).to_string();
    let router = format!("tcp/{}:7447", net.hosts[1].address);
    let ready = dir.join("ready");
    let mut peer = spawn_peer(
        &net.hosts[1],
        &py,
        "zenoh_peer.py",
        &["--endpoint", &router, "--domain", &domain, "--surface", "stabilator", "--airspeed-m-s", "42.5", "--seconds", "60", "--ready-file", ready.to_str().unwrap()],
        &dir,
        "peer",
    );
    common::wait_ready(&ready, &dir.join("peer.err"), "the router on host B");
    let config = dir.join("zenoh.toml");
    std::fs::write(&config, format!("[node]\nname = \"freeplay\"\nrmw = \"zenoh\"\nzenoh_connect = [\"{router}\"]\n")).unwrap();
    let node = freeplay_in(&net.hosts[0]).args(["run", "--no-record", "--config"]).arg(&config).env("ROS_DOMAIN_ID", &domain).env_remove("RMW_IMPLEMENTATION").stdout(log(&dir, "node.out")).stderr(log(&dir, "node.err")).spawn().unwrap();
    let mut node = Guard(node);
    let status = wait_bounded(&mut peer.0, Duration::from_secs(90), "the Zenoh peer on host B");
    assert!(status.success(), "peer: {}\nnode: {}", read(&dir, "peer.err"), read(&dir, "node.err"));
    interrupt(&node.0);
    let node_status = wait_bounded(&mut node.0, Duration::from_secs(20), "the node on host A, after SIGINT,");
    assert!(node_status.success(), "node: {}", read(&dir, "node.err"));
    let r: serde_json::Value = serde_json::from_str(&read(&dir, "peer.json")).unwrap();
    assert_eq!(r["airspeed_subscription_found"], true, "the node's token crossed the link");
    let states = r["states"].as_array().unwrap();
    assert!(states.len() > 100, "{} states crossed from host A", states.len());
    assert_eq!(r["followed"], true, "the airspeed from host B is flown on host A");
    assert!(states.iter().any(|s| s["true_airspeed_m_s"] == 42.5));
    drop(net);
    let _ = std::fs::remove_dir_all(&dir);
}
