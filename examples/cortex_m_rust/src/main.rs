//! Closed loops of mpc-gen's emitted Rust controllers on a bare-metal Cortex-M4F.
//!
//! `$MPC_GEN_DIR/controllers.rs` (see build.rs) holds the controllers (each the
//! `<name>.rs` that mpc-gen writes, as a module), one data module per closed loop
//! (`STEPS`, `HAS_WU`, `HAS_WY` and the plant as f64 arrays `X0`, `AP`, `BP`, `CY`,
//! `BV`, `DV`, `V`, `WU`, `WY`: see `examples/cortex_m/main.c`, whose loop this is,
//! operation for operation) and `fn run_all()`, which runs
//! `closed_loop!(controller, data, measured | unmeasured)` for each. Output, by
//! semihosting, per loop: `ctrl <name>`, then per step
//!
//!     k status iterations u(k)... x(k)...
//!
//! (u as the bits of each f32 in 8 hexadecimal digits, x as the bits of each f64 in 16),
//! then `end <steps>`: the lines of the C driver, so the two compare as text.
#![no_std]
#![no_main]

use core::panic::PanicInfo;

use cortex_m_rt::{entry, exception, ExceptionFrame};
use cortex_m_semihosting::{debug, hio};

/// One output line, written by semihosting when complete.
pub struct Line {
    buf: [u8; 1024],
    len: usize,
}

impl Line {
    pub const fn new() -> Self {
        Line {
            buf: [0; 1024],
            len: 0,
        }
    }

    pub fn text(&mut self, s: &str) {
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

    pub fn dec(&mut self, v: i64) {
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

    pub fn hex(&mut self, v: u64, digits: u32) {
        self.byte(b' ');
        for i in (0..digits).rev() {
            self.byte(b"0123456789abcdef"[((v >> (4 * i)) & 0xf) as usize]);
        }
    }

    pub fn f32(&mut self, v: f32) {
        self.hex(u64::from(v.to_bits()), 8);
    }

    pub fn f64(&mut self, v: f64) {
        self.hex(v.to_bits(), 16);
    }

    /// Ends the line and writes it.
    pub fn flush(&mut self) {
        self.byte(b'\n');
        if let Ok(mut out) = hio::hstdout() {
            let _ = out.write_all(&self.buf[..self.len]);
        }
        self.len = 0;
    }
}

impl Default for Line {
    fn default() -> Self {
        Self::new()
    }
}

/// Gives v(k) to the controller when it has measured disturbances.
macro_rules! set_measured {
    (measured, $c:expr, $ctrl:ident, $data:ident, $k:expr) => {{
        let mut vk = [0.0 as $ctrl::Real; $ctrl::NV];
        for (d, s) in vk.iter_mut().zip($data::V[$k].iter()) {
            *d = *s as $ctrl::Real;
        }
        $c.set_measured(&vk);
    }};
    (unmeasured, $c:expr, $ctrl:ident, $data:ident, $k:expr) => {};
}

/// Runs the closed loop of the controller module `$ctrl` on the plant of the data module
/// `$data` (the loop of examples/cortex_m/main.c).
macro_rules! closed_loop {
    ($ctrl:ident, $data:ident, $measured:ident) => {{
        use $ctrl::{Real, NU, NV, NX, NY, WINDOW};
        const MEAS: usize = if $ctrl::HAS_ESTIMATOR { NY } else { NX };
        let mut line = $crate::Line::new();
        line.text("ctrl ");
        line.text(stringify!($ctrl));
        line.flush();
        let mut c = $ctrl::Controller::new();
        let mut xp = $data::X0;
        let mut meas = [0.0 as Real; MEAS];
        let mut r = [0.0 as Real; WINDOW];
        for k in 0..$data::STEPS {
            if $ctrl::HAS_ESTIMATOR {
                // The measured output, each product summed separately.
                for (i, m) in meas.iter_mut().enumerate() {
                    let mut cx = 0.0f64;
                    for j in 0..NX {
                        cx += $data::CY[i * NX + j] * xp[j];
                    }
                    let mut yi = cx;
                    if NV > 0 {
                        let mut dvv = 0.0f64;
                        let row = &$data::DV[i * NV..(i + 1) * NV];
                        for (dj, vj) in row.iter().zip($data::V[k].iter()) {
                            dvv += dj * vj;
                        }
                        yi = cx + dvv;
                    }
                    if $data::HAS_WY {
                        yi += $data::WY[k][i];
                    }
                    *m = yi as Real;
                }
            } else {
                for (m, x) in meas.iter_mut().zip(xp.iter()) {
                    *m = *x as Real;
                }
            }
            set_measured!($measured, c, $ctrl, $data, k);
            $ctrl::reference(k as u64, &mut r);
            let (u, st) = c.step(&meas, &r);
            line.dec(k as i64);
            line.text(" ");
            line.dec(i64::from(st));
            line.text(" ");
            line.dec(i64::from(c.last_iterations()));
            for ui in u {
                line.f32(ui);
            }
            for xi in xp {
                line.f64(xi);
            }
            line.flush();
            // The plant, the products summed separately.
            let mut ud = [0.0f64; NU];
            for (i, d) in ud.iter_mut().enumerate() {
                *d = f64::from(u[i]);
                if $data::HAS_WU {
                    *d += $data::WU[k][i];
                }
            }
            let mut ax = [0.0f64; NX];
            let mut bu = [0.0f64; NX];
            for i in 0..NX {
                for j in 0..NX {
                    ax[i] += $data::AP[i * NX + j] * xp[j];
                }
                for j in 0..NU {
                    bu[i] += $data::BP[i * NU + j] * ud[j];
                }
            }
            for i in 0..NX {
                xp[i] = ax[i] + bu[i];
                if NV > 0 {
                    let mut bvv = 0.0f64;
                    let row = &$data::BV[i * NV..(i + 1) * NV];
                    for (bj, vj) in row.iter().zip($data::V[k].iter()) {
                        bvv += bj * vj;
                    }
                    xp[i] += bvv;
                }
            }
        }
        line.text("end ");
        line.dec($data::STEPS as i64);
        line.flush();
    }};
}

include!(concat!(env!("MPC_GEN_DIR"), "/controllers.rs"));

#[entry]
fn main() -> ! {
    run_all();
    debug::exit(debug::EXIT_SUCCESS);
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
