//! Worst-case delay of the sample tick by the image's global critical sections, from its
//! machine code.
//!
//! PIT0 has the highest priority (`firmware/teensy/src/priorities.rs`), so only code that masks
//! every interrupt (PRIMASK: `cpsid i` … `cpsie i`) can hold it off. Each `cpsid i` in the image
//! starts a section; its cost is the longest path, in core cycles, from there to a `cpsie i` (or
//! a `msr primask`), following branches inside the function and adding the worst path of every
//! function it calls. A path that reaches its function's return still masked belongs to a
//! nested section (interrupts were already off when it started): it ends there, and the outer
//! section counts it.
//!
//! Cycle costs are upper bounds from the Cortex-M4 Technical Reference Manual (r0p1, §3.3.1,
//! "Cortex-M4 instruction set summary"): 1 per data-processing instruction, 2 per load or store,
//! 1 + N for a register list of N, a branch or call 1 + P with the pipeline refill P ≤ 3,
//! divisions 12, barriers 4. Every instruction also pays the flash's wait states as if no
//! prefetch buffer ever hit: the K20 runs its flash at a third of the core clock (72 / 24 MHz,
//! the clock dividers in `firmware/teensy/src/clock.rs`; K20 Sub-Family Data Sheet, "Flash
//! timing": 25 MHz at most), so 2 extra cycles per fetch, and 2 more for a load from a literal
//! pool in flash. Paths into a panic end there: the device resets and sampling starts over.
//!
//! A loop inside a section, an indirect call or a jump table cannot be bounded this way: the
//! section is reported as unbounded, with the address, rather than given a number.

use anyhow::{Context, Result};
use object::{Object, ObjectSection, ObjectSymbol, SymbolKind};
use std::collections::{BTreeMap, HashMap};

/// Exception entry on the Cortex-M4 (TRM §5.5.1: 12 cycles), plus the vector fetch and the
/// handler's first fetch from flash at 2 wait states each.
pub const ENTRY_CYCLES: u32 = 12 + 2 + 2;
/// The shortest entry: tail-chaining from another exception (TRM §5.5.1: 6 cycles).
pub const TAIL_CHAIN_CYCLES: u32 = 6;
/// Flash wait states per fetch at 72 MHz core / 24 MHz flash.
const FLASH_WAIT: u32 = 2;
/// Pipeline refill after a taken branch (TRM: P = 1 to 3).
const REFILL: u32 = 3;
/// A copy or fill of constant length, per byte, as if done a byte at a time (load 2, store 2,
/// count 1, compare 1, branch 4, each with its fetch wait): compiler-builtins copies words when
/// it can, so this is an upper bound.
const COPY_CYCLES_PER_BYTE: u32 = 4 + 4 + 3 + 3 + 6;
/// The same per word, for the aligned forms (`__aeabi_memcpy4`/`8`, `memclr4`/`8`).
const COPY_CYCLES_PER_WORD: u32 = COPY_CYCLES_PER_BYTE;
/// A copy's entry, alignment checks and return.
const COPY_OVERHEAD_CYCLES: u32 = 60;

/// One critical section and its worst case.
#[derive(Debug, Clone)]
pub struct Section {
    /// Address of its `cpsid i`.
    pub addr: u32,
    /// The function it is in (demangled).
    pub function: String,
    /// Worst-case cycles with interrupts masked, or why they cannot be bounded.
    pub cycles: Result<u32, String>,
    /// Source frames of its `cpsid i`, innermost first: (function, file, line).
    pub source: Vec<(String, String, u32)>,
    /// Source frames of each direct call (`bl`, tail `b.w`) of the function it is in.
    pub callers: Vec<Vec<(String, String, u32)>>,
}

/// When a section can run, from its source.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// In `main` before the sample tick is unmasked: it cannot delay a tick.
    StartUp,
    /// In the panic handler: sampling is over, the device resets.
    Panic,
    /// Any other time: it counts.
    Running,
}

impl Section {
    /// When it runs: `main.rs` frames before `unmask_line` (the line that unmasks PIT0) are
    /// start-up, `panic.rs` frames the panic path.
    /// A section in a function of its own (not inlined into `main`) takes the phase of its
    /// function's call sites when they all agree.
    pub fn phase(&self, unmask_line: u32) -> Phase {
        if let Some(p) = phase_of(&self.source, unmask_line) {
            return p;
        }
        let callers: Vec<Option<Phase>> = self
            .callers
            .iter()
            .map(|frames| phase_of(frames, unmask_line))
            .collect();
        match callers.first() {
            Some(&Some(first)) if callers.iter().all(|c| *c == Some(first)) => first,
            _ => Phase::Running,
        }
    }
}

/// The phase the source frames `frames` say, if they are in `main` or the panic handler.
fn phase_of(frames: &[(String, String, u32)], unmask_line: u32) -> Option<Phase> {
    let in_file = |f: &str| frames.iter().find(|(_, file, _)| file.ends_with(f));
    if in_file("teensy/src/panic.rs").is_some() {
        return Some(Phase::Panic);
    }
    match in_file("teensy/src/main.rs") {
        Some((function, _, line)) if function.contains("__cortex_m_rt_main") => {
            Some(if *line < unmask_line {
                Phase::StartUp
            } else {
                Phase::Running
            })
        }
        _ => None,
    }
}

/// The line of `main.rs` (`source`) that unmasks the sample tick.
pub fn unmask_line(main_rs: &str) -> Option<u32> {
    main_rs
        .lines()
        .position(|l| l.contains("NVIC::unmask(pac::Interrupt::PIT0)"))
        .map(|i| i as u32 + 1)
}

/// The sample tick's jitter bound of the receiver image at `elf`, in core cycles, and its
/// summary line; fails if a section that can run while sampling has no bound.
pub fn check(elf: &std::path::Path) -> Result<(u32, String)> {
    let main_rs = crate::util::root().join("firmware/teensy/src/main.rs");
    let main_src = std::fs::read_to_string(&main_rs)
        .with_context(|| format!("reading {}", main_rs.display()))?;
    let line = unmask_line(&main_src).with_context(|| {
        format!(
            "{} no longer unmasks PIT0 with `NVIC::unmask(pac::Interrupt::PIT0)`",
            main_rs.display()
        )
    })?;
    let all = sections(elf)?;
    let mut worst: Option<(u32, &Section)> = None;
    for s in all.iter().filter(|s| s.phase(line) == Phase::Running) {
        let cycles = s.cycles.as_ref().map_err(|why| {
            anyhow::anyhow!(
                "the critical section at {:#x} ({}) can delay the sample tick without bound: {why}",
                s.addr,
                s.place()
            )
        })?;
        if worst.is_none_or(|(c, _)| *cycles > c) {
            worst = Some((*cycles, s));
        }
    }
    let (cycles, place) = worst
        .map(|(c, s)| (c, s.place()))
        .unwrap_or((0, "none".into()));
    let jitter = cycles + ENTRY_CYCLES - TAIL_CHAIN_CYCLES;
    let startup = all
        .iter()
        .filter(|s| s.phase(line) != Phase::Running)
        .count();
    Ok((
        jitter,
        format!(
            "sample tick jitter ≤ {jitter} cycles = {:.1} µs at 72 MHz (longest critical section \
             while sampling: {cycles} cycles, {place}; {} sections, {startup} of them at start-up \
             or in the panic path)",
            f64::from(jitter) / 72.0,
            all.len()
        ),
    ))
}

impl Section {
    /// Where it is in the source: the outermost frame in the firmware's own code that is not
    /// `main`, or the innermost one.
    pub fn place(&self) -> String {
        let ours = |f: &&(String, String, u32)| f.1.contains("/firmware/");
        let frame = self
            .source
            .iter()
            .filter(ours)
            .find(|f| !f.0.contains("__cortex_m_rt_main"))
            .or_else(|| self.source.first());
        match frame {
            Some((function, file, line)) => {
                let file = file
                    .rsplit_once("/firmware/")
                    .map(|(_, f)| f)
                    .unwrap_or(file);
                format!("{function} at firmware/{file}:{line}")
            }
            None => format!("{} at {:#x}", self.function, self.addr),
        }
    }
}

/// The inline frames at `addr`, innermost first.
fn source_frames(loader: &addr2line::Loader, addr: u32) -> Vec<(String, String, u32)> {
    let mut out = Vec::new();
    let Ok(mut frames) = loader.find_frames(u64::from(addr)) else {
        return out;
    };
    while let Ok(Some(f)) = frames.next() {
        let function = f
            .function
            .as_ref()
            .and_then(|n| n.raw_name().ok())
            .map(|n| format!("{:#}", rustc_demangle::demangle(&n)))
            .unwrap_or_default();
        let (file, line) = f
            .location
            .map(|l| (l.file.unwrap_or("").to_string(), l.line.unwrap_or(0)))
            .unwrap_or_default();
        out.push((function, file, line));
    }
    out
}

/// What an instruction does to the control flow.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Flow {
    Next,
    /// Unconditional branch to an address.
    Jump(u32),
    /// Conditional branch: the target or the next instruction.
    Branch(u32),
    /// Direct call.
    Call(u32),
    Return,
    /// Re-enables interrupts (`cpsie i`, `msr primask`).
    Unmask,
    /// Ends the path (bkpt, udf: a halt or a trap).
    Halt,
    /// Cannot be followed statically.
    Unknown(&'static str),
}

/// One decoded instruction.
#[derive(Debug, Clone, Copy)]
struct Insn {
    len: u32,
    cycles: u32,
    flow: Flow,
    /// `it` with the number of instructions it makes conditional.
    it: u32,
}

fn sign_extend(v: u32, bits: u32) -> i32 {
    ((v << (32 - bits)) as i32) >> (32 - bits)
}

/// Target of a 32-bit `bl` / `b.w` (T1 / T4 encodings) at `addr`.
fn wide_branch_target(addr: u32, hw1: u32, hw2: u32) -> u32 {
    let s = (hw1 >> 10) & 1;
    let i1 = !(((hw2 >> 13) & 1) ^ s) & 1;
    let i2 = !(((hw2 >> 11) & 1) ^ s) & 1;
    let imm = (s << 24) | (i1 << 23) | (i2 << 22) | ((hw1 & 0x3FF) << 12) | ((hw2 & 0x7FF) << 1);
    addr.wrapping_add(4)
        .wrapping_add(sign_extend(imm, 25) as u32)
}

/// Decodes the instruction at `addr` (`hw1`, and `hw2` for a 32-bit one).
fn decode(addr: u32, hw1: u32, hw2: u32) -> Insn {
    let wide = matches!(hw1 >> 11, 0b11101..=0b11111);
    let mut i = Insn {
        len: if wide { 4 } else { 2 },
        cycles: 1,
        flow: Flow::Next,
        it: 0,
    };
    let taken = 1 + REFILL;
    if !wide {
        match hw1 {
            0xB662 => i.flow = Flow::Unmask,
            0x4770 => {
                i.flow = Flow::Return;
                i.cycles = taken;
            }
            _ if hw1 & 0xFF00 == 0xBF00 && hw1 & 0xF != 0 => {
                // it: the mask's lowest set bit marks the block's end (ARMv7-M ARM A7.7.38).
                i.it = 4 - (hw1 & 0xF).trailing_zeros();
            }
            _ if hw1 & 0xFF87 == 0x4700 => i.flow = Flow::Unknown("indirect branch (bx)"),
            _ if hw1 & 0xFF87 == 0x4780 => i.flow = Flow::Unknown("indirect call (blx)"),
            _ if hw1 & 0xFF00 == 0xBD00 => {
                i.flow = Flow::Return; // pop {…, pc}
                i.cycles = 1 + (hw1 & 0xFF).count_ones() + 1 + REFILL;
            }
            _ if hw1 & 0xFE00 == 0xB400 || hw1 & 0xFE00 == 0xBC00 => {
                i.cycles = 1 + (hw1 & 0xFF).count_ones() + ((hw1 >> 8) & 1); // push / pop
            }
            _ if hw1 & 0xF000 == 0xC000 => i.cycles = 1 + (hw1 & 0xFF).count_ones(), // ldm/stm
            _ if hw1 & 0xFF00 == 0xBE00 || hw1 & 0xFF00 == 0xDE00 => i.flow = Flow::Halt,
            _ if hw1 & 0xF000 == 0xD000 && hw1 & 0x0F00 != 0x0F00 => {
                let off = sign_extend((hw1 & 0xFF) << 1, 9);
                i.flow = Flow::Branch(addr.wrapping_add(4).wrapping_add(off as u32));
                i.cycles = taken;
            }
            _ if hw1 & 0xF800 == 0xE000 => {
                let off = sign_extend((hw1 & 0x7FF) << 1, 12);
                i.flow = Flow::Jump(addr.wrapping_add(4).wrapping_add(off as u32));
                i.cycles = taken;
            }
            _ if hw1 & 0xF500 == 0xB100 => {
                // cbz / cbnz
                let off = (((hw1 >> 9) & 1) << 6) | (((hw1 >> 3) & 0x1F) << 1);
                i.flow = Flow::Branch(addr.wrapping_add(4).wrapping_add(off));
                i.cycles = taken;
            }
            _ if hw1 & 0xF800 == 0x4800 => i.cycles = 2 + FLASH_WAIT, // ldr rT, [pc, #imm]
            _ if (0x5000..0xA000).contains(&hw1) => i.cycles = 2,     // loads and stores
            _ => {}
        }
        i.cycles += FLASH_WAIT;
        return i;
    }
    let regs = (hw2 & 0xFFFF).count_ones();
    if hw1 & 0xF800 == 0xF000 && hw2 & 0xD000 == 0xD000 {
        i.flow = Flow::Call(wide_branch_target(addr, hw1, hw2));
        i.cycles = taken;
    } else if hw1 & 0xF800 == 0xF000 && hw2 & 0xD000 == 0x9000 {
        i.flow = Flow::Jump(wide_branch_target(addr, hw1, hw2));
        i.cycles = taken;
    } else if hw1 & 0xF800 == 0xF000 && hw2 & 0xD000 == 0x8000 && (hw1 >> 6) & 0xE != 0xE {
        // b<c>.w (T3)
        let imm = (((hw1 >> 10) & 1) << 20)
            | (((hw2 >> 11) & 1) << 19)
            | (((hw2 >> 13) & 1) << 18)
            | ((hw1 & 0x3F) << 12)
            | ((hw2 & 0x7FF) << 1);
        i.flow = Flow::Branch(
            addr.wrapping_add(4)
                .wrapping_add(sign_extend(imm, 21) as u32),
        );
        i.cycles = taken;
    } else if hw1 & 0xFFF0 == 0xF380 && hw2 & 0xFF00 == 0x8800 && hw2 & 0xFF == 0x10 {
        i.flow = Flow::Unmask; // msr primask, rN
        i.cycles = 2;
    } else if hw1 == 0xF3EF || hw1 & 0xFFF0 == 0xF380 {
        i.cycles = 2; // mrs / msr
    } else if hw1 == 0xF3BF && hw2 & 0xFF00 == 0x8F00 {
        i.cycles = 4; // dsb / dmb / isb
    } else if hw1 & 0xFFF0 == 0xE8D0 && hw2 & 0xFFE0 == 0xF000 {
        i.flow = Flow::Unknown("jump table (tbb/tbh)");
    } else if hw1 == 0xE8BD && hw2 & 0x8000 != 0 {
        i.flow = Flow::Return; // pop.w {…, pc}
        i.cycles = 1 + regs + REFILL;
    } else if hw1 == 0xF85D && hw2 == 0xFB04 {
        i.flow = Flow::Return; // ldr pc, [sp], #4
        i.cycles = 2 + REFILL;
    } else if hw1 & 0xFE40 == 0xE800 && hw1 & 0x0180 != 0 {
        i.cycles = 1 + regs; // ldm / stm (push.w, pop.w)
    } else if hw1 & 0xFE40 == 0xE840 && hw1 & 0x0120 != 0 {
        i.cycles = 3; // ldrd / strd
    } else if hw1 & 0xFFF0 == 0xFBB0 || hw1 & 0xFFF0 == 0xFB90 {
        i.cycles = 12; // udiv / sdiv
    } else if hw1 & 0xFE00 == 0xF800 {
        i.cycles = if hw1 & 0xF == 0xF { 2 + FLASH_WAIT } else { 2 }; // loads, stores
    }
    i.cycles += FLASH_WAIT;
    i
}

/// The image's code and functions.
struct Image<'a> {
    base: u32,
    text: &'a [u8],
    /// Function start → (demangled name, end).
    functions: BTreeMap<u32, (String, u32)>,
}

impl Image<'_> {
    fn half(&self, addr: u32) -> Option<u32> {
        let off = addr.checked_sub(self.base)? as usize;
        let b = self.text.get(off..off + 2)?;
        Some(u32::from(u16::from_le_bytes([b[0], b[1]])))
    }

    fn insn(&self, addr: u32) -> Option<Insn> {
        let hw1 = self.half(addr)?;
        let hw2 = self.half(addr + 2).unwrap_or(0);
        Some(decode(addr, hw1, hw2))
    }

    fn function_at(&self, addr: u32) -> Option<(u32, &str, u32)> {
        let (&start, (name, end)) = self.functions.range(..=addr).next_back()?;
        (addr < *end).then_some((start, name.as_str(), *end))
    }
}

fn is_panic(name: &str) -> bool {
    [
        "panic",
        "slice_index_fail",
        "unwrap_failed",
        "expect_failed",
    ]
    .iter()
    .any(|p| name.contains(p))
}

/// Longest paths, memoised per (address, masked-section?) start.
struct Walker<'a, 'b> {
    image: &'b Image<'a>,
    /// Worst cycles from an address to the end of its path (section end or return).
    memo: HashMap<(u32, bool), Result<u32, String>>,
    /// Addresses on the current path (a repeat is a loop).
    on_path: Vec<u32>,
}

impl Walker<'_, '_> {
    /// Worst cycles from `addr`: to an unmask when `section`, else to the function's return.
    /// `it` counts the instructions left in an IT block (each may or may not execute).
    fn longest(&mut self, addr: u32, section: bool, it: u32) -> Result<u32, String> {
        if it == 0
            && let Some(r) = self.memo.get(&(addr, section))
        {
            return r.clone();
        }
        if self.on_path.contains(&addr) {
            let f = self.image.function_at(addr).map(|f| f.1).unwrap_or("?");
            return Err(format!("loop at {addr:#x} in {f}"));
        }
        let insn = self
            .image
            .insn(addr)
            .ok_or_else(|| format!("{addr:#x} is outside the code"))?;
        self.on_path.push(addr);
        let next = addr + insn.len;
        let conditional = it > 0;
        let it_next = if insn.it > 0 {
            insn.it
        } else {
            it.saturating_sub(1)
        };
        let rest = match insn.flow {
            Flow::Next => self.longest(next, section, it_next),
            Flow::Unmask if section => Ok(0),
            Flow::Unmask => self.longest(next, section, it_next),
            Flow::Return | Flow::Halt if conditional => self.longest(next, section, it_next),
            Flow::Return | Flow::Halt => Ok(0),
            Flow::Jump(t) if conditional => self
                .follow_jump(addr, t, section)
                .and_then(|a| Ok(a.max(self.longest(next, section, it_next)?))),
            Flow::Jump(t) => self.follow_jump(addr, t, section),
            Flow::Branch(t) => {
                let a = self.longest(t, section, 0)?;
                Ok(a.max(self.longest(next, section, it_next)?))
            }
            Flow::Call(t) if self.never_returns(t) => Ok(0),
            Flow::Call(t) => self
                .call_at(addr, t)
                .and_then(|c| Ok(c + self.longest(next, section, it_next)?)),
            Flow::Unknown(what) => Err(format!("{what} at {addr:#x}")),
        };
        self.on_path.pop();
        let r = rest.map(|c| c + insn.cycles);
        if it == 0 {
            self.memo.insert((addr, section), r.clone());
        }
        r
    }

    /// A jump inside the function, or a tail call out of it (a call that ends the path).
    fn follow_jump(&mut self, from: u32, to: u32, section: bool) -> Result<u32, String> {
        let same =
            self.image.function_at(from).map(|f| f.0) == self.image.function_at(to).map(|f| f.0);
        if same {
            self.longest(to, section, 0)
        } else {
            self.call(to)
        }
    }

    fn never_returns(&self, target: u32) -> bool {
        self.image
            .function_at(target)
            .is_some_and(|f| is_panic(f.1))
    }

    /// A call at `at` to `target`: a copy or fill of a length set just before (`movs r2, #n`)
    /// costs [`COPY_CYCLES_PER_BYTE`] per byte; any other callee its worst path.
    fn call_at(&mut self, at: u32, target: u32) -> Result<u32, String> {
        let name = self.image.function_at(target).map(|f| f.1).unwrap_or("");
        // AEABI run-time ABI §4.3.4: memcpy/memmove(dest, src, n) take n in r2, memclr(dest, n)
        // and memset(dest, n, c) in r1; the 4- and 8-suffixed forms have aligned pointers.
        let length_reg = if name.contains("memcpy") || name.contains("memmove") {
            Some(2)
        } else if name.contains("memclr") || name.contains("memset") {
            Some(1)
        } else {
            None
        };
        if let Some(n) = length_reg.and_then(|r| self.constant_length(at, r)) {
            let aligned = name.ends_with('4') || name.ends_with('8');
            let per_byte = if aligned {
                COPY_CYCLES_PER_WORD.div_ceil(4)
            } else {
                COPY_CYCLES_PER_BYTE
            };
            return Ok(COPY_OVERHEAD_CYCLES + per_byte * n);
        }
        self.call(target)
    }

    /// The length a `movs rN, #imm8` or `movw rN, #imm16` sets in the few instructions before
    /// the call at `at`, if one does.
    fn constant_length(&self, at: u32, reg: u32) -> Option<u32> {
        (1..=6).find_map(|back| {
            let a = at.checked_sub(2 * back)?;
            let hw = self.image.half(a)?;
            if hw & 0xFF00 == 0x2000 | (reg << 8) {
                return Some(hw & 0xFF);
            }
            let hw2 = self.image.half(a + 2)?;
            (hw & 0xFBF0 == 0xF240 && hw2 & 0x8F00 == reg << 8).then_some({
                ((hw & 0xF) << 12)
                    | (((hw >> 10) & 1) << 11)
                    | (((hw2 >> 12) & 7) << 8)
                    | (hw2 & 0xFF)
            })
        })
    }

    /// Worst cycles of a call to `target`, to its return.
    fn call(&mut self, target: u32) -> Result<u32, String> {
        let name = self
            .image
            .function_at(target)
            .map(|f| f.1.to_string())
            .unwrap_or_else(|| format!("{target:#x}"));
        if is_panic(&name) {
            return Ok(0);
        }
        // A callee's own `cpsie` (nested section) does not end the caller's section: walk it
        // to its return.
        let saved = std::mem::take(&mut self.on_path);
        let r = self
            .longest(target, false, 0)
            .map_err(|e| format!("{e} (called from the section)"));
        self.on_path = saved;
        r
    }
}

/// Every global critical section of the 32-bit LE ARM ELF at `path`, with its worst case.
pub fn sections(path: &std::path::Path) -> Result<Vec<Section>> {
    let elf_bytes = &std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let loader = addr2line::Loader::new(path)
        .map_err(|e| anyhow::anyhow!("reading the debug info of {}: {e}", path.display()))?;
    let elf = object::read::elf::ElfFile32::<object::LittleEndian>::parse(elf_bytes)
        .context("not a 32-bit LE ELF")?;
    let text = elf
        .section_by_name(".text")
        .context("the image has no .text")?;
    let mut functions = BTreeMap::new();
    for s in elf.symbols() {
        if s.kind() == SymbolKind::Text && s.size() > 0 {
            let start = s.address() as u32 & !1;
            let name = rustc_demangle::demangle(s.name().unwrap_or("?")).to_string();
            functions
                .entry(start)
                .or_insert((name, start + s.size() as u32));
        }
    }
    let image = Image {
        base: text.address() as u32,
        text: text.data()?,
        functions,
    };
    let mut found = Vec::new();
    for (&start, (name, end)) in &image.functions {
        let mut a = start;
        while a < *end {
            let Some(insn) = image.insn(a) else { break };
            if image.half(a) == Some(0xB672) {
                found.push((a, name.clone()));
            }
            a += insn.len;
        }
    }
    // Direct call sites by callee start.
    let mut call_sites: HashMap<u32, Vec<u32>> = HashMap::new();
    for (&start, (_, end)) in &image.functions {
        let mut a = start;
        while a < *end {
            let Some(insn) = image.insn(a) else { break };
            if let Flow::Call(t) | Flow::Jump(t) = insn.flow
                && image.functions.contains_key(&t)
                && t != start
            {
                call_sites.entry(t).or_default().push(a);
            }
            a += insn.len;
        }
    }
    let mut out = Vec::new();
    for (addr, function) in found {
        let start = image.function_at(addr).map(|f| f.0).unwrap_or(addr);
        let callers = call_sites
            .get(&start)
            .map(|sites| sites.iter().map(|&a| source_frames(&loader, a)).collect())
            .unwrap_or_default();
        let mut w = Walker {
            image: &image,
            memo: HashMap::new(),
            on_path: Vec::new(),
        };
        let cycles = w.longest(addr, true, 0);
        out.push(Section {
            addr,
            function,
            cycles,
            source: source_frames(&loader, addr),
            callers,
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn branches_decode_to_their_targets() {
        // b.n +4 at 0x100: 0xE002 → 0x108; beq -4 at 0x100: 0xD0FE → 0x100 (a loop to itself).
        assert_eq!(decode(0x100, 0xE002, 0).flow, Flow::Jump(0x108));
        assert_eq!(decode(0x100, 0xD0FE, 0).flow, Flow::Branch(0x100));
        // cbz r0, +8 at 0x200: 0xB120 → 0x20C.
        assert_eq!(decode(0x200, 0xB120, 0).flow, Flow::Branch(0x20C));
        // bl +0x1000 at 0x1000: F001 F800 → 0x2004.
        assert_eq!(decode(0x1000, 0xF001, 0xF800).flow, Flow::Call(0x2004));
    }

    #[test]
    fn masking_instructions_are_recognised() {
        assert_eq!(decode(0, 0xB662, 0).flow, Flow::Unmask); // cpsie i
        assert_eq!(decode(0, 0xF380, 0x8810).flow, Flow::Unmask); // msr primask, r0
        assert_eq!(decode(0, 0xBD10, 0).flow, Flow::Return); // pop {r4, pc}
        assert_eq!(decode(0, 0xBF08, 0).it, 1); // it eq
        assert_eq!(decode(0, 0xBF0C, 0).it, 2); // ite eq
    }

    /// A hand-assembled section: `cpsid i; ldr r0,[r1]; cmp r0,#0; beq skip; adds r0,#1;
    /// skip: cpsie i; bx lr`, costed by hand from the table above.
    #[test]
    fn a_section_costs_its_longest_path() {
        let code: [u16; 7] = [0xB672, 0x6808, 0x2800, 0xD000, 0x3001, 0xB662, 0x4770];
        let bytes: Vec<u8> = code.iter().flat_map(|h| h.to_le_bytes()).collect();
        let image = Image {
            base: 0x1000,
            text: &bytes,
            functions: BTreeMap::from([(0x1000, ("f".to_string(), 0x100E))]),
        };
        let mut w = Walker {
            image: &image,
            memo: HashMap::new(),
            on_path: Vec::new(),
        };
        let w8 = FLASH_WAIT;
        // cpsid 1, ldr 2, cmp 1, beq 4 (costed as taken either way), then the longer way on:
        // adds 1, and cpsie 1.
        let expected = (1 + w8) + (2 + w8) + (1 + w8) + (1 + REFILL + w8) + (1 + w8) + (1 + w8);
        assert_eq!(w.longest(0x1000, true, 0), Ok(expected));
    }

    /// Diagnostic on an image the user names: `INLOCK_JITTER_ELF=path cargo test -p xtask
    /// tick_jitter_from_the_environment -- --ignored --nocapture`.
    #[test]
    #[ignore = "needs INLOCK_JITTER_ELF"]
    fn tick_jitter_from_the_environment() {
        let path = std::env::var("INLOCK_JITTER_ELF").expect("INLOCK_JITTER_ELF");
        let main_rs =
            std::fs::read_to_string(crate::util::root().join("firmware/teensy/src/main.rs"))
                .expect("main.rs");
        let line = unmask_line(&main_rs).expect("the unmask line");
        for s in sections(std::path::Path::new(&path)).expect("sections") {
            println!(
                "{:#x} {:?} {:?} in {}",
                s.addr,
                s.phase(line),
                s.cycles,
                s.function
            );
            for f in &s.source {
                println!("    {} {}:{}", f.0, f.1, f.2);
            }
        }
    }

    #[test]
    fn a_loop_in_a_section_is_unbounded() {
        // cpsid i; subs r0,#1; bne .-2; cpsie i
        let code: [u16; 4] = [0xB672, 0x3801, 0xD1FD, 0xB662];
        let bytes: Vec<u8> = code.iter().flat_map(|h| h.to_le_bytes()).collect();
        let image = Image {
            base: 0x1000,
            text: &bytes,
            functions: BTreeMap::from([(0x1000, ("f".to_string(), 0x1008))]),
        };
        let mut w = Walker {
            image: &image,
            memo: HashMap::new(),
            on_path: Vec::new(),
        };
        let r = w.longest(0x1000, true, 0);
        assert!(r.as_ref().is_err_and(|e| e.contains("loop")), "{r:?}");
    }
}
