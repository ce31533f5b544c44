// Laser unit firmware sketch: the device side of laser_driver/doc/PROTOCOL.md, protocol version 1.
//
// NOT BUILT FOR A BOARD in the weedbot project (no Arduino toolchain, no board here). Its protocol
// logic is compiled for the PC against stand-in headers (host_check/) and replayed against the
// transcripts of PROTOCOL.md by test/test_protocol_doc.py. It mirrors the rules of
// laser_driver.simulator.DeviceModel: frames, CRC-16/CCITT-FALSE, NAK reasons, fault codes, the
// heartbeat watchdog, the on-time cap, interlock and e-stop, slew-limited axes, no firing while
// moving or disarmed, and SWEEP (the beam moved at constant rates while it is on, the angles
// computed from the sweep's start). Build it with the Arduino IDE or arduino-cli for an AVR board
// (Uno/Nano: Servo library) or an ESP32 (ESP32Servo library), then check it on the bench against
// laser_driver.device.LaserDevice before trusting it.
//
// Wiring: pan and tilt hobby servos on PAN_PIN / TILT_PIN; the laser driver's TTL enable on
// LASER_PIN (HIGH = on); interlock and e-stop as normally-closed contacts to ground on
// INTERLOCK_PIN / ESTOP_PIN with the internal pull-ups, so a broken wire reads as open /
// pressed. Put the interlock and e-stop in series with the laser supply as well: firmware
// alone is not a safety function.

#if defined(ESP32)
#include <ESP32Servo.h>
#else
#include <Servo.h>
#endif
#include <string.h>
#include <stdlib.h>

// --- configuration --------------------------------------------------------------------------
const int PAN_PIN = 9;
const int TILT_PIN = 10;
const int LASER_PIN = 7;
const int INTERLOCK_PIN = 2;
const int ESTOP_PIN = 3;
const unsigned long HEARTBEAT_TIMEOUT_MS = 500;
const unsigned long MAX_ON_MS = 500;
const float SLEW_RAD_S = 3.0;
const float PAN_MIN = -0.6, PAN_MAX = 0.6, TILT_MIN = -0.6, TILT_MAX = 0.6;   // rad
const float SERVO_CENTRE_US = 1500.0;
const float SERVO_US_PER_RAD = 636.62;     // 180 degrees over 500..2500 us; calibrate per servo
const float SETTLE_RAD = 0.001;
const char FIRMWARE[] = "laser-unit-ino 1.0";
const int PROTOCOL_VERSION = 1;
const int MAX_FRAME = 128;                 // bytes from '$' to '\n' inclusive
const int MAX_ARGS = 4;
const int MAX_TEXT = 64;

enum NakReason {
  NAK_CHECKSUM = 1, NAK_SYNTAX = 2, NAK_UNKNOWN_COMMAND = 3, NAK_BAD_ARGUMENTS = 4, NAK_VERSION = 5,
  NAK_NOT_ARMED = 6, NAK_MOVING = 7, NAK_INTERLOCK_OPEN = 8, NAK_ESTOP = 9, NAK_OUT_OF_RANGE = 10, NAK_FIRING = 11
};
enum FaultCode { FAULT_NONE = 0, FAULT_HEARTBEAT_TIMEOUT = 2, FAULT_INTERLOCK_OPEN = 3, FAULT_ESTOP = 4 };

// --- device state ---------------------------------------------------------------------------
Servo panServo, tiltServo;
bool armed = false, laserOn = false;
unsigned long shotStartMs = 0, shotMs = 0, lastFrameMs = 0, lastTickUs = 0;
float pan = 0, tilt = 0, targetPan = 0, targetTilt = 0;
// A SWEEP in progress: the axes' angles and rates when the beam came on (only while laserOn).
bool sweeping = false;
unsigned long sweepStartUs = 0;
float sweepPan = 0, sweepTilt = 0, sweepPanRate = 0, sweepTiltRate = 0;
int latchedCode = FAULT_NONE;
const char *latchedText = "";
bool interlockSeen = true, estopSeen = false;
unsigned int deviceSeq = 0;

// Receiving: the frame from its '$', without the line end.
char rx[MAX_FRAME + 1];
int rxLen = 0;
bool inFrame = false, skipping = false;

// Sending: one frame at a time.
char tx[MAX_FRAME + 1];
int txLen = 0;

bool interlockClosed() { return digitalRead(INTERLOCK_PIN) == LOW; }
bool estopPressed() { return digitalRead(ESTOP_PIN) == HIGH; }
bool moving() { return fabs(targetPan - pan) > SETTLE_RAD || fabs(targetTilt - tilt) > SETTLE_RAD; }

uint16_t crc16(const char *data, int length) {
  uint16_t crc = 0xFFFF;
  for (int i = 0; i < length; ++i) {
    crc ^= (uint16_t)(uint8_t)data[i] << 8;
    for (int bit = 0; bit < 8; ++bit) crc = (crc & 0x8000) ? (uint16_t)((crc << 1) ^ 0x1021) : (uint16_t)(crc << 1);
  }
  return crc;
}

// --- frame building -------------------------------------------------------------------------
void put(char c) {
  if (txLen < MAX_FRAME - 6) tx[txLen++] = c;      // room kept for "*CRC\n"
}

void putText(const char *text) {
  for (int i = 0; text[i] && i < MAX_TEXT; ++i) {
    char c = text[i];
    put(c == ',' ? ';' : (c < 0x20 || c > 0x7e || c == '$' || c == '*') ? '?' : c);
  }
}

void putUnsigned(unsigned long value) {
  char digits[11];
  ultoa(value, digits, 10);
  putText(digits);
}

void putReal(float value) {                         // 6 decimals, no printf float support needed on AVR
  long micro = lround(value * 1e6);
  if (micro < 0) { put('-'); micro = -micro; }
  putUnsigned(micro / 1000000L);
  put('.');
  long fraction = micro % 1000000L;
  for (long scale = 100000L; scale > 0; scale /= 10) put('0' + (fraction / scale) % 10);
}

void begin(const char *command) {
  txLen = 0;
  put('$');
  putUnsigned(deviceSeq);
  deviceSeq = (deviceSeq + 1) & 0xFFFF;
  put(',');
  putText(command);
}

void field() { put(','); }

void send() {
  uint16_t crc = crc16(tx + 1, txLen - 1);
  const char *hex = "0123456789ABCDEF";
  tx[txLen++] = '*';
  for (int shift = 12; shift >= 0; shift -= 4) tx[txLen++] = hex[(crc >> shift) & 0xF];
  tx[txLen++] = '\n';
  Serial.write((const uint8_t *)tx, txLen);
}

void nak(long seq, int reason, const char *text) {
  if (seq < 0) return;                              // seq unreadable: drop silently
  begin("NAK"); field(); putUnsigned(seq); field(); putUnsigned(reason); field(); putText(text);
  send();
}

void ackStart(long seq) { begin("ACK"); field(); putUnsigned(seq); }

// --- safety ---------------------------------------------------------------------------------
void laserOff() {
  laserOn = false;
  sweeping = false;                                 // the axes stop where the sweep has brought them
  digitalWrite(LASER_PIN, LOW);
}

void trip(int code, const char *text) {
  laserOff();
  armed = false;
  latchedCode = code;
  latchedText = text;
  begin("FAULT"); field(); putUnsigned(code); field(); putText(text);
  send();
}

float approach(float position, float target, float step) {
  if (fabs(target - position) <= step) return target;
  return position + (target > position ? step : -step);
}

float clampTo(float value, float low, float high) { return value < low ? low : value > high ? high : value; }

void tick() {
  unsigned long nowUs = micros();
  float step = SLEW_RAD_S * (nowUs - lastTickUs) * 1e-6;
  lastTickUs = nowUs;
  if (sweeping) {                                   // from the start, not step by step: no drift
    float elapsed = (nowUs - sweepStartUs) * 1e-6;
    pan = clampTo(sweepPan + sweepPanRate * elapsed, PAN_MIN, PAN_MAX);
    tilt = clampTo(sweepTilt + sweepTiltRate * elapsed, TILT_MIN, TILT_MAX);
    targetPan = pan;                                // the target follows: the axes are not "moving"
    targetTilt = tilt;
  }
  pan = approach(pan, targetPan, step);
  tilt = approach(tilt, targetTilt, step);
  panServo.writeMicroseconds((int)(SERVO_CENTRE_US + pan * SERVO_US_PER_RAD));
  tiltServo.writeMicroseconds((int)(SERVO_CENTRE_US + tilt * SERVO_US_PER_RAD));

  unsigned long now = millis();                     // unsigned differences survive the wrap
  if (laserOn && now - shotStartMs >= shotMs) laserOff();
  bool estop = estopPressed(), interlock = interlockClosed();
  if (estop && !estopSeen) trip(FAULT_ESTOP, "e-stop pressed");
  if (!interlock && interlockSeen) trip(FAULT_INTERLOCK_OPEN, "interlock opened");
  estopSeen = estop;
  interlockSeen = interlock;
  if (armed && now - lastFrameMs > HEARTBEAT_TIMEOUT_MS) trip(FAULT_HEARTBEAT_TIMEOUT, "heartbeat timeout");
}

// --- argument parsing (as strict as laser_driver/protocol.py) -------------------------------
bool isDigit(char c) { return c >= '0' && c <= '9'; }

// Digits without leading zeros, at most `maxDigits`; returns the end or NULL.
const char *scanDigits(const char *p, int maxDigits) {
  if (!isDigit(*p)) return NULL;
  if (*p == '0') return p + 1;
  int n = 0;
  while (isDigit(*p) && n < maxDigits) { ++p; ++n; }
  return isDigit(*p) ? NULL : p;
}

bool parseInteger(const char *text, long minimum, long maximum, long *out) {
  const char *p = text + (*text == '-');
  const char *end = scanDigits(p, 9);
  if (!end || *end) return false;
  *out = atol(text);
  return *out >= minimum && *out <= maximum;
}

bool parseReal(const char *text, float *out) {
  const char *p = scanDigits(text + (*text == '-'), 9);
  if (!p) return false;
  if (*p == '.') {
    int n = 0;
    for (++p; isDigit(*p); ++p) ++n;
    if (n < 1 || n > 9) return false;
  }
  if (*p) return false;
  *out = atof(text);
  return true;
}

long leadingSeq(const char *body) {                 // -1 unless the seq field is well formed
  const char *end = scanDigits(body, 5);
  if (!end || (*end != ',' && *end != '\0' && *end != '*')) return -1;
  long seq = atol(body);
  return seq <= 65535 ? seq : -1;
}

// --- commands -------------------------------------------------------------------------------
const char *unsafeInputs(int *reason) {
  if (estopPressed()) { *reason = NAK_ESTOP; return "e-stop pressed"; }
  if (!interlockClosed()) { *reason = NAK_INTERLOCK_OPEN; return "interlock open"; }
  return NULL;
}

// A shot's on-time: its first argument (duration_ms), capped at the max on-time.
bool grantedMs(const char *arg, unsigned long *out) {
  long requested;
  if (!parseInteger(arg, 1, 65535, &requested)) return false;
  *out = min((unsigned long)requested, MAX_ON_MS);
  return true;
}

// Why FIRE or SWEEP may not fire now (NULL: it may), in the order of the NAK reasons.
const char *cannotFire(int *reason) {
  const char *why = unsafeInputs(reason);
  if (why) return why;
  if (!armed) { *reason = NAK_NOT_ARMED; return "not armed"; }
  if (moving()) { *reason = NAK_MOVING; return "axes moving"; }
  if (laserOn) { *reason = NAK_FIRING; return "a shot is on; STOP it first"; }
  return NULL;
}

// Laser on for `granted` ms; with a non-zero rate the axes sweep from where they stand.
void beamOn(unsigned long granted, float panRate, float tiltRate) {
  shotMs = granted;
  shotStartMs = millis();
  sweeping = panRate != 0 || tiltRate != 0;
  sweepStartUs = micros();
  sweepPan = pan;
  sweepTilt = tilt;
  sweepPanRate = panRate;
  sweepTiltRate = tiltRate;
  laserOn = true;
  digitalWrite(LASER_PIN, HIGH);
}

void command(long seq, const char *name, char **args, int argCount) {
  struct Spec { const char *name; int args; };
  static const Spec specs[] = {{"HELLO", 1}, {"HB", 0}, {"STATUS", 0}, {"ARM", 0}, {"DISARM", 0},
                               {"AIM", 2}, {"FIRE", 1}, {"SWEEP", 3}, {"STOP", 0}};
  int index = -1;
  for (int i = 0; i < (int)(sizeof(specs) / sizeof(specs[0])); ++i) if (!strcmp(name, specs[i].name)) index = i;
  if (index < 0) { nak(seq, NAK_UNKNOWN_COMMAND, "unknown command"); return; }
  if (argCount != specs[index].args) { nak(seq, NAK_BAD_ARGUMENTS, "wrong number of arguments"); return; }
  int reason;
  const char *why;
  switch (index) {
    case 0: {                                        // HELLO
      long version;
      if (!parseInteger(args[0], 0, 65535, &version)) { nak(seq, NAK_BAD_ARGUMENTS, "bad protocol_version"); return; }
      if (version != PROTOCOL_VERSION) { nak(seq, NAK_VERSION, "device speaks protocol 1 only"); return; }
      ackStart(seq);
      field(); putUnsigned(PROTOCOL_VERSION); field(); putText(FIRMWARE);
      field(); putUnsigned(MAX_ON_MS); field(); putUnsigned(HEARTBEAT_TIMEOUT_MS);
      field(); putReal(PAN_MIN); field(); putReal(PAN_MAX); field(); putReal(TILT_MIN); field(); putReal(TILT_MAX);
      field(); putReal(SLEW_RAD_S);
      break;
    }
    case 1:                                          // HB
      ackStart(seq);
      break;
    case 2: {                                        // STATUS
      int code = latchedCode;
      const char *text = latchedText;
      if (estopPressed()) { code = FAULT_ESTOP; text = "e-stop pressed"; }
      else if (!interlockClosed()) { code = FAULT_INTERLOCK_OPEN; text = "interlock open"; }
      ackStart(seq);
      field(); put(armed ? '1' : '0'); field(); put(laserOn ? '1' : '0'); field(); put(moving() ? '1' : '0');
      field(); put(interlockClosed() ? '1' : '0'); field(); put(estopPressed() ? '1' : '0');
      field(); putReal(pan); field(); putReal(tilt); field(); putUnsigned(code); field(); putText(text);
      break;
    }
    case 3:                                          // ARM
      if ((why = unsafeInputs(&reason))) { nak(seq, reason, why); return; }
      armed = true;
      latchedCode = FAULT_NONE;
      latchedText = "";
      ackStart(seq);
      break;
    case 4:                                          // DISARM
      laserOff();
      armed = false;
      ackStart(seq);
      break;
    case 5: {                                        // AIM
      float p, t;
      if (!parseReal(args[0], &p) || !parseReal(args[1], &t)) { nak(seq, NAK_BAD_ARGUMENTS, "bad angle"); return; }
      if (p < PAN_MIN || p > PAN_MAX || t < TILT_MIN || t > TILT_MAX) { nak(seq, NAK_OUT_OF_RANGE, "beyond limits"); return; }
      laserOff();                                    // a new aim ends the shot: only a SWEEP moves the beam
      targetPan = p;
      targetTilt = t;
      float travel = max(fabs(p - pan), fabs(t - tilt));
      ackStart(seq); field(); putUnsigned((unsigned long)ceil(travel / SLEW_RAD_S * 1000));
      break;
    }
    case 6: {                                        // FIRE: the axes hold still
      unsigned long granted;
      if (!grantedMs(args[0], &granted)) { nak(seq, NAK_BAD_ARGUMENTS, "bad duration_ms"); return; }
      if ((why = cannotFire(&reason))) { nak(seq, reason, why); return; }
      beamOn(granted, 0, 0);
      ackStart(seq); field(); putUnsigned(granted);
      break;
    }
    case 7: {                                        // SWEEP: FIRE with the axes moving at constant rates
      unsigned long granted;
      float panRate, tiltRate;
      if (!grantedMs(args[0], &granted)) { nak(seq, NAK_BAD_ARGUMENTS, "bad duration_ms"); return; }
      if (!parseReal(args[1], &panRate) || !parseReal(args[2], &tiltRate)) { nak(seq, NAK_BAD_ARGUMENTS, "bad rate"); return; }
      // Per axis, as the model: its rate, then where it would end (from its target, after the granted on-time).
      if (fabs(panRate) > SLEW_RAD_S) { nak(seq, NAK_OUT_OF_RANGE, "pan_rate beyond the slew rate"); return; }
      float panEnd = targetPan + panRate * granted / 1000;
      if (panEnd < PAN_MIN || panEnd > PAN_MAX) { nak(seq, NAK_OUT_OF_RANGE, "sweep ends beyond pan limits"); return; }
      if (fabs(tiltRate) > SLEW_RAD_S) { nak(seq, NAK_OUT_OF_RANGE, "tilt_rate beyond the slew rate"); return; }
      float tiltEnd = targetTilt + tiltRate * granted / 1000;
      if (tiltEnd < TILT_MIN || tiltEnd > TILT_MAX) { nak(seq, NAK_OUT_OF_RANGE, "sweep ends beyond tilt limits"); return; }
      if ((why = cannotFire(&reason))) { nak(seq, reason, why); return; }
      beamOn(granted, panRate, tiltRate);
      ackStart(seq); field(); putUnsigned(granted);
      break;
    }
    case 8:                                          // STOP
      laserOff();
      ackStart(seq);
      break;
  }
  send();
}

// A complete line in rx (from '$', line end removed): checked in the order of PROTOCOL.md 2.1.
void handleLine() {
  if (rxLen > 0 && rx[rxLen - 1] == '\r') --rxLen;
  rx[rxLen] = '\0';
  char *body = rx + 1;
  char *star = strrchr(body, '*');
  long seq = leadingSeq(body);
  if (!star) { nak(seq, NAK_SYNTAX, "no * before the checksum"); return; }
  const char *crcText = star + 1;
  bool hexOk = strlen(crcText) == 4;
  uint16_t claimed = 0;
  for (int i = 0; hexOk && i < 4; ++i) {
    char c = crcText[i];
    hexOk = isDigit(c) || (c >= 'A' && c <= 'F');
    claimed = (claimed << 4) | (isDigit(c) ? c - '0' : c - 'A' + 10);
  }
  if (!hexOk) { nak(seq, NAK_SYNTAX, "checksum must be 4 upper-case hex digits"); return; }
  if (claimed != crc16(body, star - body)) { nak(seq, NAK_CHECKSUM, "bad checksum"); return; }
  for (char *p = body; p < star; ++p) {
    if ((uint8_t)*p > 0x7e) { nak(seq, NAK_SYNTAX, "frame contains non-ASCII bytes"); return; }
    if (*p < 0x20 || *p == '*') { nak(seq, NAK_BAD_ARGUMENTS, "forbidden character"); return; }
  }
  *star = '\0';
  char *fields[2 + MAX_ARGS];
  int count = 0;
  for (char *p = body; ; ) {                          // split at ',' in place; empty fields kept
    if (count == 2 + MAX_ARGS) { nak(seq, NAK_BAD_ARGUMENTS, "too many arguments"); return; }
    fields[count++] = p;
    char *comma = strchr(p, ',');
    if (!comma) break;
    *comma = '\0';
    p = comma + 1;
  }
  if (count < 2 || seq < 0) { nak(seq, NAK_SYNTAX, "frame needs a seq and a command"); return; }
  size_t n = strlen(fields[1]);
  bool commandOk = n >= 1 && n <= 8;
  for (size_t i = 0; commandOk && i < n; ++i) commandOk = fields[1][i] >= 'A' && fields[1][i] <= 'Z';
  if (!commandOk) { nak(seq, NAK_SYNTAX, "command must be 1..8 upper-case letters"); return; }
  lastFrameMs = millis();                             // any intact frame feeds the watchdog
  command(seq, fields[1], fields + 2, count - 2);
}

// The stream decoder: '$' starts a frame, '\n' ends it, an overlong line is skipped.
void receive(char c) {
  if (c == '$') {
    if (inFrame) { rx[rxLen] = '\0'; nak(leadingSeq(rx + 1), NAK_SYNTAX, "frame interrupted by a new $"); }
    rx[0] = '$';
    rxLen = 1;
    inFrame = true;
    skipping = false;
  } else if (c == '\n') {
    if (inFrame) handleLine();
    inFrame = skipping = false;
  } else if (inFrame) {
    rx[rxLen++] = c;
    if (rxLen >= MAX_FRAME) { inFrame = false; skipping = true; }
  }
}

void setup() {
  pinMode(LASER_PIN, OUTPUT);
  digitalWrite(LASER_PIN, LOW);
  pinMode(INTERLOCK_PIN, INPUT_PULLUP);
  pinMode(ESTOP_PIN, INPUT_PULLUP);
  panServo.attach(PAN_PIN);
  tiltServo.attach(TILT_PIN);
  Serial.begin(115200);
  interlockSeen = interlockClosed();
  estopSeen = estopPressed();
  lastTickUs = micros();
  lastFrameMs = millis();
}

void loop() {
  tick();
  while (Serial.available() > 0) {
    receive((char)Serial.read());
    tick();
  }
}
