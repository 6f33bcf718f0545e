//! The Rust version of `app.c`: the generated controller `servo` (servo.yaml: f32,
//! `codegen.footprint: small`) on a bare-metal Cortex-M4F, what you copy into a
//! `no_std` project with the controller's `servo.rs`.
//!
//! Each sample k it measures the state, asks the controller for u(k) and applies it; the
//! "plant" is the controller's own model (`servo::MODEL_A`, `MODEL_B`, simulated in f64
//! from x(0) = 0) so that the program runs alone on QEMU: on a board, read your sensors
//! and drive your actuator instead. The output is app.c's, line for line and bit for bit:
//!
//!     k status iterations u(k) x(k)...
//!
//! (u as the bits of the f32 in 8 hexadecimal digits, x as the bits of each f64 in 16),
//! then `end <steps>` and a summary. `cargo run --release` runs it under QEMU
//! (`.cargo/config.toml`).
#![no_std]
#![no_main]
// The loops are app.c's, index for index (the same sums in the same order).
#![allow(clippy::needless_range_loop)]

use core::panic::PanicInfo;

use cortex_m_rt::{entry, exception, ExceptionFrame};
use cortex_m_semihosting::{debug, hio};

// `mod servo;` at the generated servo.rs (build.rs).
include!(concat!(env!("OUT_DIR"), "/controller.rs"));

use servo::{Controller, Real, NU, NX, NY, WINDOW};

/// The spec's `simulation.steps`.
const STEPS: usize = 200;

/// What the controller measures: the state, or y = C x with an estimator.
const MEAS: usize = if servo::HAS_ESTIMATOR { NY } else { NX };

const _: () = assert!(
    servo::NV == 0,
    "feed measured disturbances with set_measured"
);

/// One output line, written by semihosting when complete.
struct Line {
    buf: [u8; 256],
    len: usize,
}

impl Line {
    const fn new() -> Self {
        Line {
            buf: [0; 256],
            len: 0,
        }
    }

    fn text(&mut self, s: &str) {
        for b in s.bytes() {
            self.byte(b);
        }
    }

    fn byte(&mut self, b: u8) {
        if let Some(slot) = self.buf.get_mut(self.len) {
            *slot = b;
            self.len += 1;
        }
    }

    fn dec(&mut self, v: i64) {
        let mut tmp = [0u8; 24];
        let mut n = 0;
        let mut a = v.unsigned_abs();
        loop {
            tmp[n] = b'0' + (a % 10) as u8;
            n += 1;
            a /= 10;
            if a == 0 {
                break;
            }
        }
        if v < 0 {
            self.byte(b'-');
        }
        while n > 0 {
            n -= 1;
            self.byte(tmp[n]);
        }
    }

    fn hex(&mut self, v: u64, digits: u32) {
        self.byte(b' ');
        for i in (0..digits).rev() {
            self.byte(b"0123456789abcdef"[((v >> (4 * i)) & 0xf) as usize]);
        }
    }

    /// Ends the line and writes it.
    fn flush(&mut self) {
        self.byte(b'\n');
        if let Ok(mut out) = hio::hstdout() {
            let _ = out.write_all(&self.buf[..self.len]);
        }
        self.len = 0;
    }
}

#[entry]
fn main() -> ! {
    let mut c = Controller::new();
    let mut x = [0.0f64; NX];
    let mut meas = [0.0 as Real; MEAS];
    let mut r = [0.0 as Real; WINDOW];
    let (mut solved, mut failed, mut worst_iter) = (0i64, 0i64, 0u32);
    let mut line = Line::new();
    for k in 0..STEPS {
        // Measure: the state (or, for a controller with an estimator, y = C x).
        if servo::HAS_ESTIMATOR {
            for (i, m) in meas.iter_mut().enumerate() {
                let mut y = 0.0f64;
                for j in 0..NX {
                    y += f64::from(servo::MODEL_C[i * NX + j]) * x[j];
                }
                *m = y as Real;
            }
        } else {
            for (m, xi) in meas.iter_mut().zip(x.iter()) {
                *m = *xi as Real;
            }
        }
        // The reference window r(k), ..., r(k+N) of the spec's trajectory.
        servo::reference(k as u64, &mut r);
        let (u, status) = c.step(&meas, &r);
        // 0: solved; 1 and 2: u usable, not guaranteed optimal; negative: a failure, u
        // is the previous input clipped to its bounds.
        if status == servo::STATUS_SOLVED {
            solved += 1;
        } else if status < 0 {
            failed += 1;
        }
        worst_iter = worst_iter.max(c.last_iterations());
        line.dec(k as i64);
        line.text(" ");
        line.dec(i64::from(status));
        line.text(" ");
        line.dec(i64::from(c.last_iterations()));
        for ui in u {
            line.hex(u64::from(ui.to_bits()), 8);
        }
        for xi in x {
            line.hex(xi.to_bits(), 16);
        }
        line.flush();
        // Apply u: x(k+1) = A x(k) + B u(k), in f64, each product summed in turn.
        let mut ax = [0.0f64; NX];
        let mut bu = [0.0f64; NX];
        for i in 0..NX {
            for j in 0..NX {
                ax[i] += f64::from(servo::MODEL_A[i * NX + j]) * x[j];
            }
            for j in 0..NU {
                bu[i] += f64::from(servo::MODEL_B[i * NU + j]) * f64::from(u[j]);
            }
        }
        for i in 0..NX {
            x[i] = ax[i] + bu[i];
        }
    }
    line.text("end ");
    line.dec(STEPS as i64);
    line.flush();
    line.dec(solved);
    line.text(" solved (status 0), ");
    line.dec(failed);
    line.text(" failed (status < 0), at most ");
    line.dec(i64::from(worst_iter));
    line.text(" iterations");
    line.flush();
    // The program fails (QEMU exits with 1) when a step failed.
    debug::exit(if failed == 0 {
        debug::EXIT_SUCCESS
    } else {
        debug::EXIT_FAILURE
    });
    halt()
}

/// After the exit call (which does not return under a debugger).
fn halt() -> ! {
    loop {
        core::hint::spin_loop();
    }
}

#[exception]
unsafe fn HardFault(_frame: &ExceptionFrame) -> ! {
    let mut line = Line::new();
    line.text("fault: HardFault");
    line.flush();
    debug::exit(debug::EXIT_FAILURE);
    halt()
}

#[panic_handler]
fn panic(_info: &PanicInfo) -> ! {
    let mut line = Line::new();
    line.text("panic");
    line.flush();
    debug::exit(debug::EXIT_FAILURE);
    halt()
}
