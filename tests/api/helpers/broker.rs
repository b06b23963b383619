//! Debian's mosquitto as the MQTT broker of a test: a throwaway config in a temp
//! dir, a password file made by `mosquitto_passwd`, a plain listener and a TLS
//! one (a test CA made by `rcgen`), persistence so that a restart keeps the
//! sessions; and `mosquitto_pub -q 1` as the publishing client. Also the history
//! benchmark's broker (`examples/history.rs` includes this file by path).

#![allow(dead_code)] // the benchmark uses what the tests do not, and the reverse

use std::io::Write;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use super::binary::free_port;

pub const MOSQUITTO: &str = "/usr/sbin/mosquitto";
pub const USER: &str = "logger";
pub const PASSWORD: &str = "s3cret:with@odd/chars";

pub struct Broker {
    dir: tempfile::TempDir,
    child: Option<Child>,
    pub port: u16,
    pub tls_port: u16,
}

impl Broker {
    /// Starts mosquitto with a password file, a plain and a TLS listener.
    pub fn start() -> Self {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        let passwd = Command::new("mosquitto_passwd")
            .args(["-c", "-b"])
            .arg(d.join("passwd"))
            .args([USER, PASSWORD])
            .status()
            .expect("mosquitto_passwd runs");
        assert!(passwd.success());
        let ca = rcgen::CertifiedIssuer::self_signed(
            {
                let mut p = rcgen::CertificateParams::new(Vec::<String>::new()).unwrap();
                p.is_ca = rcgen::IsCa::Ca(rcgen::BasicConstraints::Unconstrained);
                p.distinguished_name
                    .push(rcgen::DnType::CommonName, "caisson-watch test CA");
                p
            },
            rcgen::KeyPair::generate().unwrap(),
        )
        .unwrap();
        let key = rcgen::KeyPair::generate().unwrap();
        let cert = rcgen::CertificateParams::new(vec!["localhost".into()])
            .unwrap()
            .signed_by(&key, &*ca)
            .unwrap();
        std::fs::write(d.join("ca.pem"), ca.pem()).unwrap();
        std::fs::write(d.join("broker.pem"), cert.pem()).unwrap();
        std::fs::write(d.join("broker.key"), key.serialize_pem()).unwrap();
        let (port, tls_port) = (free_port(), free_port());
        // Started as root, mosquitto would drop to its own user, who cannot
        // write the temp dir: the log and the saved sessions.
        let me = Command::new("id").arg("-un").output().expect("id runs");
        let me = String::from_utf8_lossy(&me.stdout).trim().to_string();
        std::fs::write(
            d.join("mosquitto.conf"),
            format!(
                "user {me}\npersistence true\npersistence_location {dir}/\nautosave_interval 1\n\
                 allow_anonymous false\npassword_file {dir}/passwd\n\
                 log_dest file {dir}/mosquitto.log\n\
                 listener {port} 127.0.0.1\n\
                 listener {tls_port} 127.0.0.1\ncafile {dir}/ca.pem\n\
                 certfile {dir}/broker.pem\nkeyfile {dir}/broker.key\n",
                dir = d.display()
            ),
        )
        .unwrap();
        let mut broker = Self {
            dir,
            child: None,
            port,
            tls_port,
        };
        broker.run();
        broker
    }

    fn run(&mut self) {
        let child = Command::new(MOSQUITTO)
            .arg("-c")
            .arg(self.dir.path().join("mosquitto.conf"))
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("mosquitto starts");
        self.child = Some(child);
        let deadline = Instant::now() + Duration::from_secs(10);
        while std::net::TcpStream::connect(("127.0.0.1", self.port)).is_err() {
            assert!(Instant::now() < deadline, "mosquitto does not listen");
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// SIGTERM (mosquitto saves its sessions and queued messages), then the
    /// same broker again on the same ports.
    pub fn restart(&mut self) {
        if let Some(mut child) = self.child.take() {
            Command::new("kill")
                .args(["-TERM", &child.id().to_string()])
                .status()
                .expect("kill runs");
            child.wait().unwrap();
        }
        self.run();
    }

    pub fn ca(&self) -> PathBuf {
        self.dir.path().join("ca.pem")
    }

    /// `mqtt://USER:PASSWORD@127.0.0.1:port`, the password escaped.
    pub fn url(&self) -> String {
        let password: String =
            percent_encoding::utf8_percent_encode(PASSWORD, percent_encoding::NON_ALPHANUMERIC)
                .to_string();
        format!("mqtt://{USER}:{password}@127.0.0.1:{}", self.port)
    }

    /// The TLS listener, by the name its certificate holds.
    pub fn tls_url(&self) -> String {
        self.url().replace("mqtt://", "mqtts://").replace(
            &format!("127.0.0.1:{}", self.port),
            &format!("localhost:{}", self.tls_port),
        )
    }

    /// Publishes `payload` to `topic` with QoS 1 on the plain listener at `port`
    /// (through its stdin, whatever its size): `true` once the broker has
    /// acknowledged it (`mosquitto_pub` exits 0 after its PUBACK).
    pub fn publish_to(port: u16, topic: &str, payload: &str) -> bool {
        let child = Command::new("mosquitto_pub")
            .args(["-h", "127.0.0.1", "-p", &port.to_string()])
            .args(["-u", USER, "-P", PASSWORD, "-q", "1", "-t", topic, "-s"])
            .stdin(Stdio::piped())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn();
        let Ok(mut child) = child else {
            return false;
        };
        let written = child
            .stdin
            .take()
            .is_some_and(|mut stdin| stdin.write_all(payload.as_bytes()).is_ok());
        child.wait().is_ok_and(|s| s.success()) && written
    }

    pub fn log(&self) -> String {
        std::fs::read_to_string(self.dir.path().join("mosquitto.log")).unwrap_or_default()
    }
}

impl Drop for Broker {
    fn drop(&mut self) {
        if let Some(mut child) = self.child.take() {
            child.kill().ok();
            child.wait().ok();
        }
    }
}
