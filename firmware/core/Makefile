# Host build of the psta float32 core: the warnings gate and a shared library for the tests.
# psta itself builds the library through psta.firmware.build (cached); this Makefile is for
# people working on the C.  `make` = `make check lib`; `make stack` prints -fstack-usage.
CC ?= cc
CSTD = -std=c99 -Wall -Wextra -Wdouble-promotion -Wfloat-conversion -Wshadow -Werror
CFLAGS ?= -O2 -ffp-contract=off
SRC = psta_law.c psta_control_math.c psta_cascade.c psta_observer.c psta_core.c \
      psta_params_presets.c
OUT ?= build

all: check lib

check:
	@mkdir -p $(OUT)
	$(CC) $(CSTD) $(CFLAGS) -fsyntax-only $(SRC)

lib:
	@mkdir -p $(OUT)
	$(CC) $(CSTD) $(CFLAGS) -fPIC -shared $(SRC) -lm -o $(OUT)/libpsta_core.so

stack:
	@mkdir -p $(OUT)
	cd $(OUT) && for f in $(SRC); do $(CC) $(CSTD) $(CFLAGS) -fstack-usage -c ../$$f; done
	@cat $(OUT)/*.su | sort -k2 -n -t'	'

clean:
	rm -rf $(OUT)

.PHONY: all check lib stack clean
