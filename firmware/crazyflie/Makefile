# PSTA as a Crazyflie out-of-tree controller (psta, firmware/crazyflie).
#
#   make CRAZYFLIE_BASE=/path/to/crazyflie-firmware      -> build/cf2.bin
#   make CRAZYFLIE_BASE=... cload                        -> flash over the radio
#
# CRAZYFLIE_BASE: a crazyflie-firmware checkout with its submodules (a git repository: the
# build stamps its version from git). PSTA_CORE: psta's float32 C core (default ../core).
# docs/firmware/crazyflie.md, "Fly it on a Crazyflie", has the whole procedure.
ifndef CRAZYFLIE_BASE
$(error set CRAZYFLIE_BASE to a crazyflie-firmware checkout, e.g. make CRAZYFLIE_BASE=~/crazyflie-firmware)
endif
PSTA_CORE ?= $(abspath $(CURDIR)/../core)
OOT := $(CURDIR)
OOT_CONFIG := $(CURDIR)/app-config
EXTRA_CFLAGS += -I$(PSTA_CORE)

include $(CRAZYFLIE_BASE)/tools/make/oot.mk
