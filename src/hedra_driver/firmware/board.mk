# arduino-mk settings shared by the real and the simulated build; run from hedra_board/.
ARDUINO_DIR = /usr/share/arduino
BOARD_TAG = mega
BOARD_SUB = atmega2560
TARGET = hedra_board
ARDUINO_LIBS =
# avr-gcc 5.4 with Debian's arduino-core-avr needs DECIMAL_DIG.
CXXFLAGS += -DDECIMAL_DIG=__DECIMAL_DIG__ -Wall
CFLAGS += -Wall
CPPFLAGS += $(HEDRA_DEFS)
include /usr/share/arduino/Arduino.mk
