# The Cortex-M4F application of this folder (app.c and the controller `servo` of
# servo.yaml), built for the target and for the host:
#
#   make run        generate, build for the Cortex-M4F, run under QEMU's mps2-an386
#   make compare    also build app.c for the host and compare the two outputs byte for byte
#   cargo run --release     the Rust version (src/main.rs): the same output
#
# The start-up code (vector table, FPU enable, .data/.bss, semihosting), the linker script
# and platform.h are those of ../cortex_m (shared with the test harness): copy them with
# app.c into your project, or point HARNESS at them.
MPC_GEN ?= mpc-gen
SPEC ?= servo.yaml
GEN ?= build
HARNESS ?= ../cortex_m
ARM_CC ?= arm-none-eabi-gcc
HOST_CC ?= cc
M4F = -mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard
# -ffp-contract=off: no fused multiply-add (the M4F has vfma.f32), so that the target
# rounds every product and sum as the host does. Never -ffast-math.
CFLAGS = -std=c99 -ffp-contract=off -Wall -Wextra
QEMU = qemu-system-arm -M mps2-an386 -nographic -monitor none -serial none \
       -semihosting-config enable=on,target=native

all: $(GEN)/app.elf $(GEN)/app-host

# servo.c, servo.h (C) and servo.rs (Rust, for cargo) from the spec.
$(GEN)/servo.c $(GEN)/servo.h: $(SPEC)
	$(MPC_GEN) $(SPEC) -o $(GEN)

$(GEN)/app.elf: app.c $(GEN)/servo.c $(GEN)/servo.h $(HARNESS)/startup.c $(HARNESS)/link.ld
	$(ARM_CC) $(M4F) $(CFLAGS) -Os -nostartfiles --specs=nosys.specs -Wl,--gc-sections \
	    -T $(HARNESS)/link.ld -I $(GEN) -I $(HARNESS) \
	    $(HARNESS)/startup.c app.c $(GEN)/servo.c -o $@

$(GEN)/app-host: app.c $(GEN)/servo.c $(GEN)/servo.h $(HARNESS)/host.c
	$(HOST_CC) $(CFLAGS) -O2 -I $(GEN) -I $(HARNESS) \
	    $(HARNESS)/host.c app.c $(GEN)/servo.c -o $@

run: $(GEN)/app.elf
	$(QEMU) -kernel $<

compare: all
	$(QEMU) -kernel $(GEN)/app.elf > $(GEN)/target.txt
	$(GEN)/app-host > $(GEN)/host.txt
	cmp $(GEN)/target.txt $(GEN)/host.txt
	@echo "bit-identical: $$(wc -l < $(GEN)/host.txt) lines"

size: $(GEN)/app.elf
	arm-none-eabi-size $<

clean:
	rm -rf $(GEN)

.PHONY: all run compare size clean
