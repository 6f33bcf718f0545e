# The closed loop of one generated controller on an emulated Cortex-M4F and on the host.
#
#   make GEN=<folder> compare   build both, run both, compare their outputs byte for byte
#   make GEN=<folder> run       run the Cortex-M4F program under QEMU
#
# <folder> holds the controller's <name>.c and <name>.h (mpc-gen, codegen.scalar: f32)
# and loop_data.h (the plant and its closed loop: see main.c). The test
# mpc-codegen/tests/cortex_m.rs leaves such a folder per example with
# MPC_CORTEX_M_KEEP=<dir>.
GEN ?= build
ARM_CC ?= arm-none-eabi-gcc
HOST_CC ?= cc
M4F = -mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard
# -ffp-contract=off: no fused multiply-add (the M4F has vfma.f32), so that the target
# rounds every product and sum as the host does. Never -ffast-math.
CFLAGS = -std=c99 -ffp-contract=off -Wall -Wextra
SRC = $(wildcard $(GEN)/*.c)
QEMU = qemu-system-arm -M mps2-an386 -nographic -monitor none -serial none \
       -semihosting-config enable=on,target=native

all: $(GEN)/loop.elf $(GEN)/loop-host

$(GEN)/loop.elf: startup.c main.c platform.h link.ld $(SRC) $(GEN)/loop_data.h
	$(ARM_CC) $(M4F) $(CFLAGS) -Os -nostartfiles --specs=nosys.specs -Wl,--gc-sections \
	    -T link.ld -I $(GEN) -I . startup.c main.c $(SRC) -o $@
	arm-none-eabi-size $@

$(GEN)/loop-host: host.c main.c platform.h $(SRC) $(GEN)/loop_data.h
	$(HOST_CC) $(CFLAGS) -O2 -I $(GEN) -I . host.c main.c $(SRC) -o $@

run: $(GEN)/loop.elf
	timeout 120 $(QEMU) -kernel $<

compare: all
	timeout 120 $(QEMU) -kernel $(GEN)/loop.elf > $(GEN)/target.txt
	$(GEN)/loop-host > $(GEN)/host.txt
	cmp $(GEN)/target.txt $(GEN)/host.txt
	@echo "bit-identical: $$(wc -l < $(GEN)/host.txt) lines"

.PHONY: all run compare
