//! One UDP socket, many vehicles: MAVLink 2 frames out (the `mavlink` crate's framing and its
//! common dialect), any MAVLink 1 or 2 frame in. Vehicles are told apart by the system id in
//! each frame's header; the bridge answers a system id at the address its packets came from.

use ::mavlink::dialects::common::MavMessage;
use ::mavlink::error::MessageReadError;
use ::mavlink::{MavHeader, MavlinkReader};
use anyhow::Context;
use std::net::{SocketAddr, UdpSocket};
use std::time::Duration;

/// One decoded frame and where it came from.
pub struct Received {
    pub from: SocketAddr,
    pub header: MavHeader,
    pub msg: MavMessage,
}

pub struct Link {
    sock: UdpSocket,
    system_id: u8,
    component_id: u8,
    seq: u8,
    buf: Vec<u8>,
    out: Vec<u8>,
    /// Datagrams that held no valid frame (bad CRC, truncated, not MAVLink).
    pub malformed: u64,
    /// Valid frames of messages outside the common dialect, or with invalid enum values.
    pub undecodable: u64,
    pub sent: u64,
}

impl Link {
    pub fn bind(addr: &str, system_id: u8, component_id: u8) -> anyhow::Result<Self> {
        let sock = UdpSocket::bind(addr)
            .with_context(|| format!("binding the MAVLink UDP socket mavlink.listen = {addr}"))?;
        sock.set_read_timeout(Some(Duration::from_millis(2)))?;
        Ok(Self {
            sock,
            system_id,
            component_id,
            seq: 0,
            buf: vec![0u8; 65_536],
            out: Vec::with_capacity(300),
            malformed: 0,
            undecodable: 0,
            sent: 0,
        })
    }

    pub fn local_addr(&self) -> std::io::Result<SocketAddr> {
        self.sock.local_addr()
    }

    /// Send one MAVLink 2 frame from the bridge's own system and component id.
    pub fn send(&mut self, to: SocketAddr, msg: &MavMessage) -> anyhow::Result<()> {
        let header = MavHeader {
            system_id: u32::from(self.system_id),
            component_id: self.component_id,
            sequence: self.seq,
        };
        self.seq = self.seq.wrapping_add(1);
        self.out.clear();
        ::mavlink::write_v2_msg(&mut self.out, header, msg).map_err(|e| {
            anyhow::anyhow!("encoding {}: {e:?}", ::mavlink::Message::message_name(msg))
        })?;
        match self.sock.send_to(&self.out, to) {
            Ok(_) => {
                self.sent += 1;
                Ok(())
            }
            // a vehicle that went away: its heartbeat timeout will say so
            Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => Ok(()),
            Err(e) => Err(e).with_context(|| format!("sending to {to}")),
        }
    }

    /// Every frame of the datagrams waiting (the first wait is up to the 2 ms read timeout).
    pub fn recv(&mut self, out: &mut Vec<Received>) -> anyhow::Result<()> {
        let mut first = true;
        loop {
            if !first {
                self.sock.set_nonblocking(true)?;
            }
            let got = self.sock.recv_from(&mut self.buf);
            if !first {
                self.sock.set_nonblocking(false)?;
            }
            first = false;
            let (n, from) = match got {
                Ok(x) => x,
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock
                            | std::io::ErrorKind::TimedOut
                            | std::io::ErrorKind::ConnectionRefused
                            // an operator's SIGUSR1/2 lands here: the loop reads the flag next
                            | std::io::ErrorKind::Interrupted
                    ) =>
                {
                    return Ok(());
                }
                Err(e) => return Err(e).context("receiving MAVLink"),
            };
            self.decode(from, n, out);
        }
    }

    fn decode(&mut self, from: SocketAddr, n: usize, out: &mut Vec<Received>) {
        let (frames, bad) = decode_datagram(&self.buf[..n], |header, msg| {
            out.push(Received { from, header, msg });
        });
        self.undecodable += u64::from(bad);
        if frames + bad == 0 {
            self.malformed += 1;
        }
    }
}

/// Every MAVLink 1 or 2 frame of the common dialect in one datagram, handed to `each`.
/// Returns (frames decoded, CRC-valid frames that did not parse: an unknown message id, an
/// enum value out of range). Bytes that are no frame are skipped; at most 64 frames are read,
/// so a hostile datagram stays cheap.
pub fn decode_datagram(bytes: &[u8], mut each: impl FnMut(MavHeader, MavMessage)) -> (u32, u32) {
    let mut reader = MavlinkReader::new(bytes);
    let (mut frames, mut bad) = (0, 0);
    for _ in 0..64 {
        match reader.read_any_message::<MavMessage>() {
            Ok((header, msg)) => {
                frames += 1;
                each(header, msg);
            }
            Err(MessageReadError::Parse(_)) => bad += 1,
            Err(_) => break, // the end of the datagram
        }
    }
    (frames, bad)
}
