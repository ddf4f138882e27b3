# Builds the exported controller: a static library, a shared library and the
# line-protocol program. Plain C99 and libm; `make CC=arm-linux-gnueabihf-gcc` to cross-build.
CC ?= cc
CFLAGS ?= -O2
# No fused multiply-add contraction: the numbers then match the package bit for bit.
STRICT = -std=c99 -Wall -Wextra -Werror -pedantic -ffp-contract=off
OBJS = bfr_controller.o bfr_numerics.o

all: libbfr_controller.a libbfr_controller.so bfr_main

%.o: %.c bfr_controller.h bfr_config.h bfr_numerics.h
	$(CC) $(STRICT) $(CFLAGS) -fPIC -c $< -o $@

libbfr_controller.a: $(OBJS)
	$(AR) rcs $@ $(OBJS)

libbfr_controller.so: $(OBJS)
	$(CC) -shared -o $@ $(OBJS) -lm

bfr_main: main.o libbfr_controller.a
	$(CC) -o $@ main.o libbfr_controller.a -lm

clean:
	rm -f $(OBJS) main.o libbfr_controller.a libbfr_controller.so bfr_main

.PHONY: all clean
