/*
 * HAL for the dsPIC33FJ128MC802 (XC16). Pin map (28-pin SPDIP/SOIC):
 *   RB14 PWM1H1  left motor PWM      RB10  left motor direction (MD10C DIR)
 *   RB12 PWM1H2  right motor PWM     RB11  right motor direction
 *   RB2  RP2 -> IC1  left encoder    RB3   RP3 -> IC2  right encoder (LM393 outputs)
 *   RB9  RP9 -> U1RX                 RB8   RP8 <- U1TX   (USB-UART converter)
 * Clock: FRC 7.37 MHz x PLL (M=43, N1=2, N2=2) -> Fosc 79.23 MHz, Fcy 39.61 MHz.
 * Interrupt handlers only move bytes, set the tick flag and report edges.
 */
#include <xc.h>

#include "../hal.h"

#pragma config FNOSC = FRC, IESO = OFF
#pragma config POSCMD = NONE, OSCIOFNC = ON, IOL1WAY = OFF, FCKSM = CSECMD
#pragma config FWDTEN = OFF
#pragma config PWMPIN = ON, HPOL = ON, LPOL = ON
#pragma config JTAGEN = OFF

#define FCY 39613750UL
#define TICK_HZ 24UL
#define PWM_HZ 1000UL
#define BAUD 9600UL
#define PWM_PERIOD ((FCY / 4UL / PWM_HZ) - 1UL) /* 1:4 prescale keeps it in 15 bits */
#define RX_RING 64u

static volatile uint8_t rx_ring[RX_RING];
static volatile uint8_t rx_head, rx_tail;
static volatile uint32_t ticks;
static volatile uint8_t tick_flag;

static void clock_init(void)
{
    PLLFBD = 41;             /* M = 43 */
    CLKDIVbits.PLLPRE = 0;   /* N1 = 2 */
    CLKDIVbits.PLLPOST = 0;  /* N2 = 2 */
    __builtin_write_OSCCONH(0x01); /* FRC with PLL */
    __builtin_write_OSCCONL(OSCCON | 0x01);
    while (OSCCONbits.COSC != 0x1) {
    }
    while (OSCCONbits.LOCK != 1) {
    }
}

static void pins_init(void)
{
    AD1PCFGL = 0xFFFF; /* all digital */
    TRISBbits.TRISB10 = 0;
    TRISBbits.TRISB11 = 0;
    LATBbits.LATB10 = 0;
    LATBbits.LATB11 = 0;
    TRISBbits.TRISB2 = 1;
    TRISBbits.TRISB3 = 1;
    __builtin_write_OSCCONL(OSCCON & ~(1 << 6)); /* unlock peripheral pin select */
    RPINR7bits.IC1R = 2;
    RPINR7bits.IC2R = 3;
    RPINR18bits.U1RXR = 9;
    RPOR4bits.RP8R = 3; /* U1TX */
    __builtin_write_OSCCONL(OSCCON | (1 << 6));
}

static void timer1_init(void)
{
    T1CON = 0;
    T1CONbits.TCKPS = 3; /* 1:256 */
    TMR1 = 0;
    PR1 = (uint16_t)(FCY / 256UL / TICK_HZ - 1UL);
    IPC0bits.T1IP = 4;
    IFS0bits.T1IF = 0;
    IEC0bits.T1IE = 1;
    T1CONbits.TON = 1;
}

static void capture_init(void)
{
    /* Timer2 is only the time base the capture module requires; edges are counted */
    T2CON = 0;
    PR2 = 0xFFFF;
    T2CONbits.TON = 1;
    IC1CON = 0;
    IC1CONbits.ICTMR = 1;
    IC1CONbits.ICI = 0;
    IC1CONbits.ICM = 1; /* capture every edge: 40 per wheel turn */
    IC2CON = 0;
    IC2CONbits.ICTMR = 1;
    IC2CONbits.ICI = 0;
    IC2CONbits.ICM = 1;
    IPC0bits.IC1IP = 4; /* same level as the tick: the handlers never nest */
    IPC1bits.IC2IP = 4;
    IFS0bits.IC1IF = 0;
    IFS0bits.IC2IF = 0;
    IEC0bits.IC1IE = 1;
    IEC0bits.IC2IE = 1;
}

static void pwm_init(void)
{
    P1TCON = 0;
    P1TCONbits.PTCKPS = 1; /* 1:4 */
    P1TCONbits.PTMOD = 0;  /* free running */
    P1TPER = (uint16_t)PWM_PERIOD;
    PWM1CON1 = 0;
    PWM1CON1bits.PMOD1 = 1; /* independent outputs */
    PWM1CON1bits.PMOD2 = 1;
    PWM1CON1bits.PEN1H = 1;
    PWM1CON1bits.PEN2H = 1;
    P1DC1 = 0;
    P1DC2 = 0;
    P1TCONbits.PTEN = 1;
}

static void uart_init(void)
{
    U1MODE = 0; /* 8N1, BRGH = 0 */
    U1BRG = (uint16_t)(FCY / (16UL * BAUD) - 1UL);
    U1STA = 0;
    IPC2bits.U1RXIP = 5;
    IFS0bits.U1RXIF = 0;
    IEC0bits.U1RXIE = 1;
    U1MODEbits.UARTEN = 1;
    U1STAbits.UTXEN = 1;
}

void hal_init(void)
{
    clock_init();
    pins_init();
    pwm_init();
    uart_init();
    capture_init();
    timer1_init();
}

int hal_uart_read(uint8_t *out)
{
    if (rx_head == rx_tail) {
        return 0;
    }
    *out = rx_ring[rx_tail];
    rx_tail = (uint8_t)((rx_tail + 1u) % RX_RING);
    return 1;
}

uint16_t hal_uart_tx_space(void) { return U1STAbits.UTXBF ? 0u : 1u; }

void hal_uart_write(uint8_t byte) { U1TXREG = byte; }

void hal_motor(uint8_t side, int16_t duty_permille)
{
    uint16_t mag = (uint16_t)(duty_permille < 0 ? -duty_permille : duty_permille);
    /* PxDCy counts half instruction cycles: full scale is 2 * (PTPER + 1) */
    uint16_t dc = (uint16_t)(((uint32_t)mag * 2UL * (PWM_PERIOD + 1UL)) / 1000UL);
    if (side == 0) {
        LATBbits.LATB10 = duty_permille < 0;
        P1DC1 = dc;
    } else {
        LATBbits.LATB11 = duty_permille < 0;
        P1DC2 = dc;
    }
}

int hal_tick_due(void)
{
    uint8_t t;
    IEC0bits.T1IE = 0;
    t = tick_flag;
    tick_flag = 0;
    IEC0bits.T1IE = 1;
    return t;
}

uint32_t hal_now_ms(void)
{
    uint32_t t;
    IEC0bits.T1IE = 0;
    t = ticks;
    IEC0bits.T1IE = 1;
    return (t * 1000UL) / TICK_HZ;
}

void hal_edges_mask(void)
{
    IEC0bits.IC1IE = 0;
    IEC0bits.IC2IE = 0;
}

void hal_edges_unmask(void)
{
    IEC0bits.IC1IE = 1;
    IEC0bits.IC2IE = 1;
}

void __attribute__((interrupt, no_auto_psv)) _T1Interrupt(void)
{
    IFS0bits.T1IF = 0;
    ticks++;
    tick_flag = 1;
}

void __attribute__((interrupt, no_auto_psv)) _U1RXInterrupt(void)
{
    IFS0bits.U1RXIF = 0;
    while (U1STAbits.URXDA) {
        uint8_t next = (uint8_t)((rx_head + 1u) % RX_RING);
        uint8_t b = (uint8_t)U1RXREG;
        if (next != rx_tail) {
            rx_ring[rx_head] = b;
            rx_head = next;
        }
    }
    if (U1STAbits.OERR) {
        U1STAbits.OERR = 0; /* lost bytes show up as a bad CRC and a resend */
    }
}

void __attribute__((interrupt, no_auto_psv)) _IC1Interrupt(void)
{
    while (IC1CONbits.ICBNE) {
        (void)IC1BUF;
    }
    IFS0bits.IC1IF = 0;
    app_on_edge(0);
}

void __attribute__((interrupt, no_auto_psv)) _IC2Interrupt(void)
{
    while (IC2CONbits.ICBNE) {
        (void)IC2BUF;
    }
    IFS0bits.IC2IF = 0;
    app_on_edge(1);
}
