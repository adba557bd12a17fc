/*
 * Stand-in for the firmware's generated include/generated/autoconf.h (made by
 * `make cf2_defconfig`): only what platform_defaults.h reads, the CF2 platform of
 * configs/cf2_defconfig.
 */
#ifndef PSTA_PIL_STUB_AUTOCONF_H
#define PSTA_PIL_STUB_AUTOCONF_H

#define CONFIG_PLATFORM_CF2 1

#endif
