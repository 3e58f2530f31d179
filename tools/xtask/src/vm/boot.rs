//! Booting the microVM for one run directory: qemu with the cached
//! kernel and initramfs, the host root shared read-only over 9p, the two
//! emulated CAN controllers; the guest's markers streamed; the only process
//! ever killed is this qemu child, by its own PID.

use super::*;

/// Kills the spawned qemu (by its own PID) unless it has already been reaped.
struct QemuGuard(Option<Child>);

impl Drop for QemuGuard {
    fn drop(&mut self) {
        if let Some(c) = self.0.as_mut() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// Boots the guest on `run`, streams its markers, waits for it to power off.
/// Returns the console log path.
pub(super) fn boot_and_run(
    opts: &VmOptions,
    img: &VmImage,
    run: &Path,
    tests: &[GuestTest],
) -> Result<PathBuf> {
    let initrd = run.join("initramfs.cpio.gz");
    provision::build_initramfs(img, &opts.root.join("tools/vm/init.sh"), &initrd)?;
    let console = run.join("console.log");
    let log = fs::File::create(&console)?;
    let mut cmd = Command::new("qemu-system-x86_64");
    cmd.args(["-accel", "tcg", "-nographic", "-no-reboot", "-nic", "none"])
        .args(["-m", &opts.memory_mib.to_string()])
        .args(["-smp", &opts.cpus.to_string()])
        .arg("-kernel")
        .arg(&img.kernel)
        .arg("-initrd")
        .arg(&initrd)
        .arg("-append")
        .arg(format!(
            "console=ttyS0 panic=-1 quiet vsc_run={} vsc_ws={}{}",
            run.display(),
            opts.root.display(),
            if opts.target_needs_share() {
                format!(" vsc_tgt={}", opts.target_dir.display())
            } else {
                String::new()
            }
        ))
        // The real CAN pair: two Kvaser PCIcan boards (one SJA1000 each) on
        // one emulated bus; the guest's kvaser_pci driver makes them can0, can1.
        .args(["-object", "can-bus,id=canbus0"])
        .args(["-device", "kvaser_pci,canbus=canbus0"])
        .args(["-device", "kvaser_pci,canbus=canbus0"])
        // multidevs=remap: the host root spans several filesystems (/proc and
        // /sys both have inode 1); without it their 9p file IDs collide and the
        // guest mounts sysfs over what it thinks is /proc as well.
        .args([
            "-virtfs",
            "local,path=/,mount_tag=host,security_model=none,readonly=on,multidevs=remap",
        ])
        // The workspace again, on its own tag: the guest mounts tmpfs over
        // /tmp, /run and /var/tmp (GUEST_TMPFS), and a clone that lives there
        // (CI may clone anywhere) must stay visible at the same path.
        .arg("-virtfs")
        .arg(format!(
            "local,path={},mount_tag=ws,security_model=none,readonly=on,multidevs=remap",
            opts.root.display()
        ))
        .arg("-virtfs")
        .arg(format!(
            "local,path={},mount_tag=out,security_model=none",
            run.display()
        ));
    if opts.target_needs_share() {
        // A target directory under /tmp (outside the workspace): the test
        // binaries and the run directory, at their own path (9p tag tgt).
        cmd.arg("-virtfs").arg(format!(
            "local,path={},mount_tag=tgt,security_model=none,readonly=on,multidevs=remap",
            opts.target_dir.display()
        ));
    }
    cmd.stdin(Stdio::null())
        .stdout(log.try_clone()?)
        .stderr(log);
    println!(
        "vcan: host kernel has no vcan; booting {} in qemu (TCG), console {}",
        img.kernel_package,
        console.display()
    );
    let started = Instant::now();
    let mut guard = QemuGuard(Some(cmd.spawn().context("starting qemu-system-x86_64")?));
    // Budget after boot: every test's timeout plus its kill grace and some slack.
    let run_budget = tests
        .iter()
        .map(|t| t.timeout + Duration::from_secs(10))
        .sum::<Duration>()
        + Duration::from_secs(30);
    let mut booted: Option<Instant> = None;
    let mut shown = 0usize;
    let fail = |what: String, guard: &mut QemuGuard| -> anyhow::Error {
        if let Some(mut c) = guard.0.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
        anyhow::anyhow!(
            "{what}; console log {}, last lines:\n{}",
            console.display(),
            provision::tail(&console, 30)
        )
    };
    let status: ExitStatus = loop {
        std::thread::sleep(Duration::from_millis(100));
        let text = fs::read(&console)
            .map(|b| String::from_utf8_lossy(&b).into_owned())
            .unwrap_or_default();
        // Only whole lines are shown; a partial last line waits for the next poll.
        let complete =
            text.lines().count() - usize::from(!text.is_empty() && !text.ends_with('\n'));
        for line in text.lines().take(complete).skip(shown) {
            // The first line can carry SeaBIOS's terminal escapes before the marker.
            if let Some(at) = line.find("VSC-VM: ") {
                println!("vm: {}", line[at + 8..].trim_end());
            }
        }
        shown = complete;
        if text.contains("VSC-VM: FATAL") {
            return Err(fail("the guest reported a fatal error".into(), &mut guard));
        }
        if booted.is_none() && text.contains("VSC-VM: booted") {
            booted = Some(Instant::now());
            println!("vm: boot took {:.1} s", started.elapsed().as_secs_f64());
        }
        let child = guard.0.as_mut().context("qemu child")?;
        if let Some(st) = child.try_wait()? {
            guard.0 = None;
            break st;
        }
        match booted {
            None if started.elapsed() > opts.boot_timeout => {
                return Err(fail(
                    format!("the VM did not boot within {:?}", opts.boot_timeout),
                    &mut guard,
                ));
            }
            Some(b) if b.elapsed() > run_budget => {
                return Err(fail(
                    format!("the guest did not finish within {run_budget:?} of booting"),
                    &mut guard,
                ));
            }
            _ => {}
        }
    };
    let tail = || provision::tail(&console, 30);
    ensure!(
        booted.is_some(),
        "qemu exited ({status}) before the guest booted; console log {}:\n{}",
        console.display(),
        tail()
    );
    ensure!(
        run.join("results/done").is_file(),
        "qemu exited ({status}) before the guest finished its tests; console log {}:\n{}",
        console.display(),
        tail()
    );
    ensure!(
        status.success(),
        "qemu exited with {status}; console log {}:\n{}",
        console.display(),
        tail()
    );
    println!(
        "vm: guest ran and powered off in {:.1} s",
        started.elapsed().as_secs_f64()
    );
    Ok(console)
}
