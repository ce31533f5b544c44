// Host stand-in for the few Arduino APIs laser_unit.ino uses, so that host_check.cpp can compile and
// run the sketch on a PC (test/test_protocol_doc.py). Time, pins and the serial port are fakes
// that host_check.cpp drives.
#pragma once
#include <algorithm>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

using std::max;
using std::min;

const int LOW = 0, HIGH = 1, OUTPUT = 1, INPUT_PULLUP = 2;

unsigned long millis();
unsigned long micros();
int digitalRead(int pin);
void digitalWrite(int pin, int value);
inline void pinMode(int, int) {}
inline char *ultoa(unsigned long value, char *text, int) {
  snprintf(text, 11, "%lu", value);
  return text;
}

struct HostSerial {
  void begin(long) {}
  int available();
  int read();
  void write(const uint8_t *data, int length);
};
extern HostSerial Serial;
