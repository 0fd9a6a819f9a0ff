//! The pepper core on a Cortex-M4F: the model file lies in flash
//! (`include_bytes!`), is checked in place by
//! [`pepper_core::model::file::ModelBytes::parse`] (envelope, CRC, every
//! field, the forest's bounds) without copying or allocating, and classifies
//! the inputs compiled in (a few feature vectors and the golden frames'
//! features), deciding on an extra viewpoint for each frame with eq. 1.
//!
//! On the target (`thumbv7em-none-eabihf`, run under
//! `qemu-system-arm -machine netduinoplus2` by `scripts/cortex-m-example.sh`)
//! it prints through semihosting, then the stack's high-water marks: the
//! reset handler paints the whole stack (cortex-m-rt's `paint-stack`), and
//! the deepest word no longer painted (`cortex_m_stack::stack_painted`) is
//! how far the stack went: after reading the model, after deciding on one
//! pepper with it (the stack painted again in between), and after the whole
//! run. It ends the emulator with exit status 0, or 1 if the model was
//! refused or a write failed (a panic prints its message and exits with 1
//! too).
//!
//! Built for the host, the same program prints the same lines (without the
//! stack's) to stdout: the script's reference on x86.
#![cfg_attr(target_os = "none", no_std, no_main)]
#![forbid(unsafe_code)]

#[cfg(target_os = "none")]
mod cortex_m4 {
    use core::fmt::Write;
    use core::hint::black_box;
    use cortex_m_rt::entry;
    use cortex_m_semihosting::debug::{self, EXIT_FAILURE, EXIT_SUCCESS};
    use cortex_m_semihosting::hio::{self, HostStream};
    use pepper_cortex_m_example::MODEL;
    use pepper_cortex_m_example::inputs::GOLDEN_FRAMES;
    use pepper_cortex_m_example::report::{
        FrameOutcome, RunError, classify_all, decide, open, write_report,
    };
    // The panic handler: prints the message and exits the emulator with 1.
    use panic_semihosting as _;

    /// Bytes of the stack written since reset: its size less the painted
    /// words left below the deepest write.
    fn stack_used() -> u32 {
        cortex_m_stack::stack_size() - cortex_m_stack::stack_painted()
    }

    /// High-water marks of one pepper, bytes from the stack's top.
    struct PepperStack {
        /// Reading the model in place.
        open: u32,
        /// Deciding on one pepper with the model read.
        decide: u32,
    }

    /// What one pepper costs: the model read in place, then (the stack
    /// painted again below this frame) the decision on the first golden
    /// frame. Kept out of line so that its frame holds nothing of the whole
    /// run's.
    #[inline(never)]
    fn one_pepper() -> Result<(FrameOutcome, PepperStack), RunError> {
        let view = open(black_box(MODEL))?;
        let open = stack_used();
        cortex_m_stack::repaint_stack();
        let outcome = decide(&view.model(), black_box(&GOLDEN_FRAMES[0]));
        let decide = stack_used();
        Ok((outcome, PepperStack { open, decide }))
    }

    /// Every input, classified and printed; `Err` if the model is refused,
    /// the first frame's outcome differs from [`one_pepper`]'s, or a write
    /// fails.
    #[inline(never)]
    fn whole_run(out: &mut HostStream, first: &FrameOutcome) -> Result<(), ()> {
        let view = open(black_box(MODEL)).map_err(drop)?;
        let outcomes = classify_all(&view);
        if outcomes.frames[0] != *first {
            writeln!(out, "the first frame decided twice differs").map_err(drop)?;
            return Err(());
        }
        write_report(out, &view, black_box(&outcomes)).map_err(drop)
    }

    fn run() -> Result<(), ()> {
        let mut out = hio::hstdout()?;
        let (first, pepper) = match one_pepper() {
            Ok(r) => r,
            Err(e) => {
                writeln!(out, "{e}").map_err(drop)?;
                return Err(());
            }
        };
        whole_run(&mut out, &first)?;
        writeln!(
            out,
            "stack: high-water mark {} bytes reading the model, {} bytes deciding on one pepper \
             with it, {} bytes for the whole run (every outcome held, and the printing), of {} bytes",
            pepper.open,
            pepper.decide,
            stack_used(),
            cortex_m_stack::stack_size()
        )
        .map_err(drop)
    }

    #[entry]
    fn main() -> ! {
        debug::exit(match run() {
            Ok(()) => EXIT_SUCCESS,
            Err(()) => EXIT_FAILURE,
        });
        // Without a debugger to take the exit, stop here.
        loop {
            core::hint::spin_loop();
        }
    }
}

/// The host's run: the same lines on stdout, exit status 1 if the model is
/// refused.
#[cfg(not(target_os = "none"))]
fn main() -> std::process::ExitCode {
    use pepper_cortex_m_example::MODEL;
    use pepper_cortex_m_example::report::{classify_all, open, write_report};
    let mut out = String::new();
    match open(core::hint::black_box(MODEL)) {
        Ok(view) => {
            write_report(&mut out, &view, &classify_all(&view)).expect("writing to a String");
            print!("{out}");
            std::process::ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("{e}");
            std::process::ExitCode::FAILURE
        }
    }
}
